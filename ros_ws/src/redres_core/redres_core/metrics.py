r"""Run metrics, computed the same way from a live run and from a bag.

For samples :math:`i = 0 \dots N` at times :math:`t_i` (torque held over each step):

.. math::

    \mathrm{rms\_tau} = \sqrt{\tfrac{1}{N+1}\textstyle\sum_i \|\tau_i\|^2},\qquad
    \mathrm{effort} = \textstyle\sum_{i<N} \|\tau_i\|^2 (t_{i+1} - t_i)
    \approx \int \|\tau\|^2 dt

and the task error :math:`e_i = \|r_{d,i} - f(q_i)\|`.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from redres_core.model import FloatArray

METRIC_KEYS: tuple[str, ...] = (
    "max_abs_tau", "rms_tau", "max_task_error", "final_task_error", "max_abs_qdot",
    "max_cond", "effort", "diverged", "t_end", "steps",
)


def _fmax(values: FloatArray) -> float:
    return float(np.max(values)) if values.size else math.nan


def summarize(t: FloatArray, tau: FloatArray, task_error: FloatArray, v: FloatArray,
              cond: FloatArray, *, diverged: bool) -> dict[str, Any]:
    """Metrics of one run or segment.

    Args:
        t: sample times [s], shape (N+1,).
        tau: commanded torques [N m], shape (N+1, nv).
        task_error: ||r_d - f(q)|| per sample [m].
        v: joint velocities [rad/s], shape (N+1, nv).
        cond: condition number of J M^(k-2) J^T per sample [-].
        diverged: whether the run stopped on divergence.

    Returns:
        dict with :data:`METRIC_KEYS`: max_abs_tau [N m], rms_tau [N m],
        max_task_error and final_task_error [m], max_abs_qdot [rad/s], max_cond [-],
        effort [N^2 m^2 s], diverged, t_end [s], steps (plant steps, N).
    """
    sq = np.einsum("ij,ij->i", tau, tau) if tau.size else np.zeros(0)
    finite = np.isfinite(sq)
    effort = float(np.sum(sq[:-1] * np.diff(t))) if t.size > 1 else 0.0
    return {
        "max_abs_tau": _fmax(np.abs(tau[np.isfinite(tau).all(axis=1)])) if tau.size
        else math.nan,
        "rms_tau": float(math.sqrt(np.mean(sq[finite]))) if finite.any() else math.nan,
        "max_task_error": _fmax(task_error),
        "final_task_error": float(task_error[-1]) if task_error.size else math.nan,
        "max_abs_qdot": _fmax(np.abs(v)),
        "max_cond": _fmax(cond),
        "effort": effort,
        "diverged": bool(diverged),
        "t_end": float(t[-1]) if t.size else 0.0,
        "steps": max(int(t.size) - 1, 0),
    }


def null_space_speed(J: FloatArray, v: FloatArray) -> float:  # noqa: N803
    r"""Self-motion speed :math:`\|(I - J^+ J) v\|` [rad/s] (Euclidean projector)."""
    Jp = np.linalg.pinv(J)  # noqa: N806
    return float(np.linalg.norm(v - Jp @ (J @ v)))
