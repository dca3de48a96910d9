r"""Analysis of one run: the metrics of a :class:`~redres_analysis.series.RunSeries`.

The series itself (a bag or a headless run as arrays) is built by
:mod:`redres_analysis.series`; its names are importable from here as well
(:func:`series_from_bag`, :func:`series_from_run`, :class:`RunSeries`,
:func:`params_from_yaml`).

:func:`metrics` computes :data:`redres_core.metrics.METRIC_KEYS` with
:func:`redres_core.metrics.summarize` on the very arrays ``redres sim --json`` uses, so
the whole-run numbers of a headless bag equal the simulator's, plus the self-motion speed

.. math::

    \|(I - J^{+} J)\,\dot q\| \quad [\mathrm{rad/s}]

(Euclidean projector, J from the model at each row; ``null_space_speed_max`` and
``null_space_speed_rms``).

:func:`segments` splits a run where a runtime parameter changes value (the controller's
``k`` column, and any parameter of the change list); :func:`analyze` gives the run and
per-segment metrics, with the run's verdict (:attr:`RunSeries.verdict`).

Units: t [s], q [rad], v [rad/s], tau/applied [N m], rd/r [m], task_error [m], cond [-].
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from redres_analysis.series import (
    INFERRED_NODE,
    RunSeries,
    _canon,
    _column_value,
    _plain,
    params_from_yaml,
    series_from_bag,
    series_from_run,
)
from redres_core.metrics import METRIC_KEYS, summarize
from redres_core.sim import RUNTIME_CONTROLLER_PARAMS
from redres_core.verdict import verdict_fields

__all__ = [
    "EXTRA_METRIC_KEYS",
    "INFERRED_NODE",
    "RunSeries",
    "Segment",
    "analyze",
    "metrics",
    "null_space_speeds",
    "params_from_yaml",
    "run_summary",
    "segments",
    "series_from_bag",
    "series_from_run",
    "verdict_of",
]

#: metrics added to :data:`redres_core.metrics.METRIC_KEYS` by :func:`metrics`.
EXTRA_METRIC_KEYS: tuple[str, ...] = ("null_space_speed_max", "null_space_speed_rms")

#: runtime parameters that ``/redres/controller_state`` carries as a column.
_COLUMN_OF = {"k": "k", "damping": "damping", "pinv": "pinv_robust"}


@dataclass
class Segment:
    """Rows ``[a, b)`` of a run during which no runtime parameter changed.

    Attributes:
        index: 0-based segment number.
        a, b: row range; t_start = t[a], t_end = t[b - 1] [s].
        params: values of the runtime parameters in force (at least ``k``).
        changed: the parameters whose value changed at row ``a`` (empty for segment 0).
    """

    index: int
    a: int
    b: int
    t_start: float
    t_end: float
    params: dict[str, Any]
    changed: dict[str, Any]

    @property
    def rows(self) -> slice:
        """``slice(a, b)``."""
        return slice(self.a, self.b)


def _per_row_params(series: RunSeries) -> dict[str, list[Any]]:
    """Per-row values of ``k`` and of every parameter named in the change list."""
    n = len(series)
    rows: dict[str, list[Any]] = {"k": [float(x) for x in series.k]}
    t_ns = series.stamps_ns
    names = []
    for _, _, name, _ in series.changes:
        if name not in rows and name not in names:
            names.append(name)
    for name in names:
        col_name = _COLUMN_OF.get(name)
        col = series.columns.get(col_name) if col_name else None
        if col is not None and np.isfinite(col).all():
            rows[name] = [_column_value(name, x) for x in col]
            continue
        value = series.params.get(name)
        values: list[Any] = [value] * n
        for t_s, _, cname, cvalue in sorted(series.changes, key=lambda c: c[0]):
            if cname != name:
                continue
            start = int(np.searchsorted(t_ns, round(t_s * 1e9), side="left"))
            for i in range(start, n):
                values[i] = cvalue
        rows[name] = values
    return rows


def segments(series: RunSeries) -> list[Segment]:
    """Split a run where ``k`` (its column) or any parameter of the change list changes.

    Segment i covers rows ``[a, b)``; its first row is the first with the new value. A
    change to the value already in force does not split.
    """
    n = len(series)
    if n == 0:
        return []
    per_row = _per_row_params(series)
    canon = {name: [_canon(x) for x in vals] for name, vals in per_row.items()}
    starts = [0]
    for i in range(1, n):
        if any(c[i] != c[i - 1] for c in canon.values()):
            starts.append(i)
    out = []
    for j, a in enumerate(starts):
        b = starts[j + 1] if j + 1 < len(starts) else n
        params = {name: _plain(vals[a]) for name, vals in per_row.items()}
        changed = ({} if j == 0 else
                   {name: _plain(vals[a]) for name, vals in per_row.items()
                    if canon[name][a] != canon[name][a - 1]})
        out.append(Segment(j, a, b, float(series.t[a]), float(series.t[b - 1]), params,
                           changed))
    return out


def null_space_speeds(series: RunSeries, rows: slice = slice(None)) -> np.ndarray:
    r"""Self-motion speed :math:`\|(I - J^+ J)\dot q\|` per row [rad/s] (NaN if q is not
    finite); J from the model (Pinocchio) at each row, pinv as
    :func:`redres_core.metrics.null_space_speed`."""
    q = series.q[rows]
    v = series.v[rows]
    robot = series.robot
    out = np.full(q.shape[0], np.nan)
    ok = np.flatnonzero(np.isfinite(q).all(axis=1) & np.isfinite(v).all(axis=1))
    if not ok.size:
        return out
    jac = np.stack([robot.jacobian(q[i]) for i in ok])           # (m, ntask, nv)
    pinv = np.linalg.pinv(jac)                                    # (m, nv, ntask)
    vv = v[ok]
    proj = vv - np.einsum("mij,mj->mi", pinv, np.einsum("mij,mj->mi", jac, vv))
    out[ok] = np.linalg.norm(proj, axis=1)
    return out


def run_summary(series: RunSeries, rows: slice = slice(None)) -> dict[str, Any]:
    """The keys of :data:`redres_core.metrics.METRIC_KEYS` of rows ``rows`` of a run
    (:func:`redres_core.metrics.summarize`, as ``redres sim``; ``diverged`` only where the
    rows include the run's last one)."""
    n = len(series)
    start, stop, _ = rows.indices(n)
    last = stop >= n and stop > start
    return summarize(series.t[rows], series.tau[rows], series.task_error[rows],
                     series.v[rows], series.cond[rows],
                     diverged=bool(series.diverged and last))


def metrics(series: RunSeries, rows: slice = slice(None)) -> dict[str, Any]:
    """Metrics of rows ``rows`` of a run: :func:`run_summary` plus
    ``null_space_speed_max`` and ``null_space_speed_rms`` [rad/s]."""
    out = run_summary(series, rows)
    ns = null_space_speeds(series, rows)
    finite = ns[np.isfinite(ns)]
    out["null_space_speed_max"] = float(finite.max()) if finite.size else math.nan
    out["null_space_speed_rms"] = (float(math.sqrt(np.mean(finite * finite)))
                                   if finite.size else math.nan)
    return {key: out[key] for key in (*METRIC_KEYS, *EXTRA_METRIC_KEYS)}


def analyze(series: RunSeries) -> dict[str, Any]:
    """Run and per-segment metrics of a run.

    Returns:
        ``{"label", "scenario", "path", "source", "params": {...}, "diverged_reason",
        the verdict (:func:`redres_core.verdict.verdict_fields`: "outcome",
        "outcome_reason", "mode", "late_steps", "held_steps", ...),
        "changes": [{t, node, name, value}], "run": metrics,
        "segments": [{index, rows: [a, b], t_start, t_end, params, changed, metrics}]}``.
    """
    segs = segments(series)
    p = series.params
    return {
        **verdict_of(series),
        "label": series.label,
        "scenario": series.scenario,
        "path": str(series.path) if series.path is not None else None,
        "source": series.source,
        "params": {name: _plain(p[name]) for name in
                   ("k", "gravity", "damping", "pinv", "regularization", "path", "dt",
                    "duration", "settle", "integrator", "mode") if name in p},
        "diverged_reason": series.diverged_reason,
        "changes": [{"t": t, "node": node, "name": name, "value": value}
                    for t, node, name, value in series.changes],
        "warnings": list(series.warnings),
        "run": metrics(series),
        "segments": [{"index": s.index, "rows": [s.a, s.b], "t_start": s.t_start,
                      "t_end": s.t_end, "params": s.params, "changed": s.changed,
                      "metrics": metrics(series, s.rows)} for s in segs],
    }


def verdict_of(series: RunSeries) -> dict[str, Any]:
    """:func:`redres_core.verdict.verdict_fields` of the run (``incomplete`` without facts)."""
    return verdict_fields(series.known_facts)


def runtime_param_names() -> tuple[str, ...]:
    """Names of the parameters that may change during a run."""
    return (*RUNTIME_CONTROLLER_PARAMS, "tau_bound")
