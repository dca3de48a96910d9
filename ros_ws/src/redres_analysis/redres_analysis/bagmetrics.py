"""Run metrics and verdict of a bag, as ``redres launch`` prints them.

One bag -> metrics path: :func:`redres_analysis.series.series_from_bag` and
:func:`redres_analysis.analysis.run_summary` (the same :func:`redres_core.metrics.summarize`
as ``redres sim``, on the arrays ``redres analyze`` and the study use), so a headless bag
and a launch bag of the same scenario give the same numbers. The verdict (``outcome`` ...)
is the one of :mod:`redres_analysis.bagverdict`.
"""

from __future__ import annotations

from typing import Any

from redres_analysis.analysis import run_summary
from redres_analysis.series import series_from_bag
from redres_bag import BagData
from redres_core.verdict import verdict_fields


def summarize_bag(data: BagData) -> dict[str, Any]:
    """:func:`~redres_analysis.analysis.run_summary` of the bag's
    :func:`~redres_analysis.series.series_from_bag`, its verdict
    (:func:`redres_core.verdict.verdict_fields` of the facts of
    :func:`redres_analysis.bagverdict.facts_of_bag`) and ``diverged_reason``.

    Args:
        data: :func:`redres_bag.read_bag` of the bag.

    Raises:
        BagFormatError: no torque or no joint states in the bag, no ``redres.params``,
            or unreadable facts.
    """
    series = series_from_bag(data)
    facts = series.known_facts
    out = run_summary(series)
    out.update(verdict_fields(facts))
    out["diverged_reason"] = facts.diverged_reason if facts.diverged else ""
    return out


__all__ = ["summarize_bag"]
