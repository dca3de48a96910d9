"""Run metrics of a bag: the same :func:`redres_core.metrics.summarize` as ``redres sim``.

The rows are the steps that have a torque (``/redres/torque``); the joint velocities
(``/joint_states``) and the condition number (``/redres/controller_state`` ``cond``) are
taken at the same stamps, the task error is the controller's ``task_error`` at those
stamps. So a headless bag and a launch bag of the same scenario give the same numbers.
The verdict (``outcome`` ...) is the one of :mod:`redres_analysis.bagverdict`.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from redres_core.metrics import summarize
from redres_core.topics import CONTROLLER_STATE, JOINT_STATES, TORQUE
from redres_core.verdict import verdict_fields

from redres_bag.bagio import BagData, BagFormatError
from redres_analysis.bagverdict import planned_steps, verdict_of_bag


def _rows_at(t_ns: np.ndarray, series_t_ns: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Rows of ``values`` (stamped ``series_t_ns``) at stamps ``t_ns``; NaN where absent."""
    out = np.full((t_ns.size,) + values.shape[1:], np.nan)
    if series_t_ns.size == 0 or t_ns.size == 0:
        return out
    order = np.argsort(series_t_ns, kind="stable")
    sorted_t = series_t_ns[order]
    idx = np.searchsorted(sorted_t, t_ns)
    idx_clip = np.minimum(idx, sorted_t.size - 1)
    hit = sorted_t[idx_clip] == t_ns
    out[hit] = values[order[idx_clip[hit]]]
    return out


def expected_steps(data: BagData) -> int | None:
    """Plant steps the bag's scenario asks for ((duration + settle) / dt), if it says."""
    return planned_steps(data)


def summarize_bag(data: BagData) -> dict[str, Any]:
    """The metrics of :func:`redres_core.metrics.summarize` of a read bag, its verdict
    (:func:`redres_core.verdict.verdict_fields` of
    :func:`redres_analysis.bagverdict.verdict_of_bag`) and ``diverged_reason``.

    Args:
        data: :func:`redres_bag.bagio.read_bag` of the bag.

    Raises:
        BagFormatError: no torque or no joint states in the bag, or unreadable facts.
    """
    data.require([TORQUE, JOINT_STATES])
    tq = data.torque
    order = np.argsort(tq.t_ns, kind="stable")
    t_ns = tq.t_ns[order]
    tau = tq.effort[order]
    js = data.joint_states
    v = _rows_at(t_ns, js.t_ns, js.velocity)
    cs = data.controller_state
    if len(cs) and CONTROLLER_STATE in data.counts:
        task_error = _rows_at(t_ns, cs.t_ns, cs.column("task_error")[:, None])[:, 0]
        cond = _rows_at(t_ns, cs.t_ns, cs.column("cond")[:, None])[:, 0]
    else:
        task_error = np.full(t_ns.size, np.nan)
        cond = np.full(t_ns.size, np.nan)
    facts, verdict = verdict_of_bag(data)
    out = summarize(t_ns * 1e-9, tau, task_error, v, cond,
                    diverged=verdict.outcome == "diverged")
    if not t_ns.size:
        out["t_end"] = 0.0
    out.update(verdict_fields(facts))
    out["diverged_reason"] = facts.diverged_reason if facts.diverged else ""
    return out


def torque_rows(data: BagData) -> tuple[np.ndarray, np.ndarray]:
    """``(t_ns, tau)`` of the bag's torques, sorted by stamp."""
    order = np.argsort(data.torque.t_ns, kind="stable")
    return data.torque.t_ns[order], data.torque.effort[order]


__all__ = ["BagFormatError", "expected_steps", "summarize_bag", "torque_rows"]
