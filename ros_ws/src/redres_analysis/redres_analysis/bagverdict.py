"""The one path from a bag to its run's verdict: bag -> :class:`RunFacts` -> ``judge``.

Every tool that reads a bag (``redres launch`` after its run, ``redres analyze``,
``redres compare``, the study) takes the verdict from here, so they cannot disagree:

- the plant's facts: the ``run_facts`` value (:data:`redres_core.verdict.FACTS_KEY`) of the
  *last* ``/diagnostics`` status named ``redres_sim`` that carries one (the plant sends
  them in its periodic statuses with ``complete`` false and in a final one at the end; the
  headless simulator writes the final one into its bag);
- ``max_task_error``: the largest ``task_error`` of the recorded
  ``/redres/controller_state`` (NaN if any is not finite), else the plant's value;
- ``foreign_messages``: the recorder's count in ``custom_data``
  (``redres.foreign_messages``; absent: 0);
- ``missing_messages``: step messages the run published but the bag lacks
  (:func:`missing_messages`), so a record that matched a publisher late is ``incomplete``,
  never ``ok``.

A bag without any facts (an old bag, a plant killed at once) is ``complete=False``: its
verdict is ``incomplete``, never ``diverged`` — a short bag is not inferred to have
diverged.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from redres_bag import BagData, BagFormatError
from redres_core import topics as T
from redres_core.errors import RedresError
from redres_core.params import NODE_SIM, ParamValue, parse_params_text, resolve
from redres_core.verdict import (
    FACTS_KEY,
    RunFacts,
    Verdict,
    expected_step_counts,
    judge,
    tolerances,
)

#: custom_data key of the recorder's count of messages from outside the launch.
META_FOREIGN: str = T.META_FOREIGN

__all__ = ["META_FOREIGN", "bag_params", "facts_of_bag", "missing_messages", "planned_steps",
           "plant_facts", "verdict_of_bag"]


def bag_params(data: BagData) -> dict[str, ParamValue] | None:
    """The resolved flat scenario of the bag's ``redres.params`` (None if absent/invalid)."""
    text = data.custom_data.get(T.META_PARAMS)
    if not text:
        return None
    try:
        return resolve(parse_params_text(text, label=T.META_PARAMS), source=T.META_PARAMS)
    except RedresError:
        return None


def planned_steps(data: BagData) -> int | None:
    """Plant steps the bag's scenario asks for (:func:`redres_core.sim.n_steps`), if known."""
    from redres_core.sim import n_steps

    params = bag_params(data)
    return None if params is None else n_steps(params)


def _is_plant(name: str) -> bool:
    return name.lstrip("/") == NODE_SIM


def plant_facts(data: BagData) -> RunFacts | None:
    """The facts of the last plant status that carries them, or None.

    "Last": the latest header stamp; at equal stamps a final report (complete,
    interrupted or diverged) wins over a periodic one, then the later message.

    Raises:
        BagFormatError: the facts value is not valid :meth:`RunFacts.to_json` output.
    """
    best: tuple[tuple[int, bool, int], RunFacts] | None = None
    for i, rec in enumerate(data.diagnostics):
        if not _is_plant(rec.name) or FACTS_KEY not in rec.values:
            continue
        try:
            facts = RunFacts.from_json(rec.values[FACTS_KEY])
        except ValueError as err:
            raise BagFormatError(data.path, f"{T.DIAGNOSTICS}: {NODE_SIM} status at "
                                            f"t = {rec.t_ns * 1e-9:.4f} s: {err}") from err
        key = (rec.t_ns, facts.complete or facts.interrupted or facts.diverged, i)
        if best is None or key >= best[0]:
            best = (key, facts)
    return None if best is None else best[1]


def _max_task_error(data: BagData) -> float | None:
    cs = data.controller_state
    if data.counts.get(T.CONTROLLER_STATE, 0) == 0 or not len(cs) or \
            "task_error" not in cs.fields:
        return None
    col = cs.column("task_error")
    return float(np.max(col)) if col.size else None


def _foreign(data: BagData) -> int:
    text = data.custom_data.get(META_FOREIGN)
    if text is None or str(text).strip() == "":
        return 0
    try:
        n = int(str(text).strip())
    except ValueError as err:
        raise BagFormatError(data.path, f"custom_data {META_FOREIGN} = {text!r} is not an "
                                        "integer") from err
    return max(n, 0)


def _steps_done(data: BagData) -> int:
    """Steps with a torque in the bag (one row per distinct torque stamp, minus one)."""
    n = int(np.unique(data.torque.t_ns).size) if len(data.torque) else 0
    return max(n - 1, 0)


def missing_messages(data: BagData, facts: RunFacts) -> dict[str, int]:
    """Per step topic, messages the run published that ``data`` lacks (only topics short):
    :func:`redres_core.verdict.expected_step_counts` of ``facts`` against the bag's counts."""
    return {topic: want - n for topic, want in expected_step_counts(facts).items()
            if (n := int(data.counts.get(topic, 0))) < want}


def facts_of_bag(data: BagData) -> RunFacts:
    """The run's facts as the bag records them (see the module docstring).

    Raises:
        BagFormatError: unreadable facts or foreign-message count.
    """
    from redres_core.sim import n_steps

    facts = plant_facts(data)
    if facts is None:
        params = bag_params(data) or {}
        source = data.custom_data.get(T.META_SOURCE, "")
        mode = "headless" if source == "sim" else str(params.get("mode", "lockstep"))
        facts = RunFacts(mode=mode, steps_planned=n_steps(params) if params else 0,
                         steps_done=_steps_done(data),
                         complete=False, **tolerances(params))
    changes: dict[str, Any] = {"foreign_messages": max(facts.foreign_messages,
                                                       _foreign(data))}
    mte = _max_task_error(data)
    if mte is not None:
        changes["max_task_error"] = mte
    changes["missing_messages"] = sum(missing_messages(data, facts).values())
    return facts.with_(**changes)


def verdict_of_bag(data: BagData) -> tuple[RunFacts, Verdict]:
    """``(facts_of_bag(data), judge(facts))``."""
    facts = facts_of_bag(data)
    return facts, judge(facts)
