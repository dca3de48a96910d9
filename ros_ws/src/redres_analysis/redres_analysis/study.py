r"""``redres study``: the seed's whole study as a grid of runs, metrics, claim verdicts, report.

The pipeline (every stage a plain function, so each can be tested on its own):

1. :func:`load_grid` reads the grid file (``config/study.yaml``, see there for the format)
   and :func:`expand` turns it into :class:`RunSpec` s: every scenario x the product of the
   axes, plus the variants (e.g. ``pinv: literal`` for k = 20). :func:`validate_specs`
   resolves every run's parameters with :mod:`redres_core.params` before anything runs, so
   a typo in a parameter name is an error naming the grid file and the parameter.
2. :func:`run_grid` runs them: headless in a :class:`~concurrent.futures.ProcessPoolExecutor`
   (:func:`run_headless_task`), or sequentially through ``redres launch`` (``--ros``,
   :func:`run_ros_task`). Each run is kept as a bag under ``<out>/bags/<run id>``; its
   metrics (:func:`run_metrics`) and the seed's single-run figures are made in the worker.
3. :func:`evaluate_claims` turns the metric table into one :class:`Verdict` per claim of
   the seed's sections 4-6 (:data:`CLAIMS`): a pure function of the rows, so it can be
   unit-tested with fabricated tables. :func:`recommend_k` ranks k over the grid.
4. :func:`write_outputs` writes ``metrics.csv``/``metrics.json``/``claims.json``,
   ``report.md`` (figures as relative links) and ``report.html`` (one self-contained file,
   figures as base64 data URIs).

Per-run metrics beyond :func:`redres_analysis.analysis.metrics` (all from the run's arrays):

* ``tau_min``/``tau_max`` [N m]: signed extremes of the commanded torque;
* ``tau_reversals``/``q_reversals``: turning points of each joint's torque / position
  whose swing exceeds 10 % of the signal's 2nd-98th percentile range (at least 0.01 rad for
  q), summed over joints: a count of oscillation half-periods that ignores noise and is
  not dominated by a single spike;
* ``peak_to_rms``: max ||tau|| / rms ||tau|| (a spike is a large value of this);
* ``late_speed_max``/``late_speed_rms``/``late_null_speed_rms`` [rad/s]: joint speed
  ||qdot|| and self-motion speed ||(I - J^+ J) qdot|| over the last 20 % of the run;
* ``pinv_disagreement``: max over (every 10th) state of the run of
  ||tau_literal - tau_robust|| / max(||tau_robust||, 1 N m): the two evaluations of J# of
  :mod:`redres_core.law` on the *same* states; inf where the literal one is not finite;
* ``exact_error`` (runs whose cond exceeds 1/eps): max over 40 sampled states (and the
  last three) of ||tau - tau_exact|| / max(||tau_exact||, 1 N m), the run's own torques
  against the law with J# evaluated in 60-digit arithmetic (mpmath) on the same state
  (:func:`exact_torque_error`), inf if a sampled torque is not finite;
  ``exact_error_finite`` the same over the finite ones. It tells whether a k = 20 run's
  behaviour is the law's or floating point's;
* ``cond0``, ``min_cond``: cond(J M^(k-2) J^T) at t = 0 and its minimum over the run.
"""

from __future__ import annotations

import base64
import csv
import datetime as _dt
import html
import json
import math
import os
import re
import subprocess
import sys
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from itertools import product
from pathlib import Path
from typing import Any, TextIO

import numpy as np
import yaml

from redres_core.errors import RedresError

EPS = float(np.finfo(float).eps)
#: a path is "followed" when the run did not diverge and max ||r_d - f(q)|| < this [m].
TRACK_TOL = 0.01
#: fraction of the run at its end used for the "late" metrics (self-motion).
LATE_FRACTION = 0.2
#: hysteresis of the reversal counts, as a fraction of the signal's robust range.
REVERSAL_FRACTION = 0.1
#: smallest swing of q counted as a reversal [rad].
REVERSAL_Q_MIN = 0.01
#: every n-th state is checked for the literal/robust disagreement.
DISAGREEMENT_STRIDE = 10
#: below this relative torque difference the two evaluations of J# agree [-].
AGREE_TOL = 1e-6
#: states per run checked against the high-precision law (runs with cond > 1/eps).
EXACT_SAMPLES = 40
#: digits of the high-precision evaluation of J# (cond reaches ~1e34 at k = 20).
EXACT_DPS = 60
#: a run's torques are "exact" when within this of the high-precision law [-].
EXACT_TOL = 1e-9

DEFAULT_GRID = "config/study.yaml"
GRID_KEYS = frozenset({"name", "description", "scenarios", "axes", "set", "variants"})
VARIANT_KEYS = frozenset({"name", "axes", "set", "scenarios"})
BASE_VARIANT = "base"


def repo_root() -> Path:
    """The repository root (``ros_ws/src/redres_analysis/redres_analysis/study.py`` -> 4 up)."""
    return Path(__file__).resolve().parents[4]


def default_grid_path() -> Path:
    """``config/study.yaml`` of the current directory if it exists, else the repo's."""
    here = Path(DEFAULT_GRID)
    return here if here.exists() else repo_root() / DEFAULT_GRID


# ======================================================================================
# grid
# ======================================================================================


@dataclass(frozen=True)
class Variant:
    """Extra runs: the grid with some axes replaced (``axes``) and parameters ``set``."""

    name: str
    axes: dict[str, list[Any]]
    set: dict[str, Any]
    scenarios: tuple[str, ...] | None = None


@dataclass
class Grid:
    """A study grid (see ``config/study.yaml``).

    Attributes:
        path: the grid file; name, description: for the report.
        scenarios: scenario name -> scenario params file (absolute).
        axes: parameter -> values; the base runs are every scenario x their product.
        set: parameters for every run.
        variants: extra run sets.
    """

    path: Path
    name: str
    description: str
    scenarios: dict[str, Path]
    axes: dict[str, list[Any]]
    set: dict[str, Any]
    variants: list[Variant] = field(default_factory=list)


@dataclass(frozen=True)
class RunSpec:
    """One run of the grid.

    Attributes:
        id: unique, file-name safe (``linear_gravity=off_damping=off_k=2``, plus
            ``_<variant>`` for variant runs); the bag is ``<out>/bags/<id>``.
        scenario: scenario name; scenario_file: its params file.
        variant: ``base`` or the variant's name.
        values: the parameters this run sets, in order (``set`` first, then axes).
    """

    id: str
    scenario: str
    scenario_file: Path
    variant: str
    values: tuple[tuple[str, Any], ...]

    def overrides(self) -> list[str]:
        """``name:=value`` overrides, read back by :func:`redres_core.params.parse_override`."""
        return [f"{name}:={_yaml_value(value)}" for name, value in self.values]


class GridError(RedresError):
    """A grid file is malformed; the message names the file and the culprit."""


def _yaml_value(value: Any) -> str:
    """A parameter value as YAML text (strings quoted, so 'on' stays a string)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_yaml_value(v) for v in value) + "]"
    raise TypeError(f"unsupported parameter value {value!r}")


def _id_value(value: Any) -> str:
    if isinstance(value, bool):
        return "on" if value else "off"
    if isinstance(value, float):
        return f"{value:g}"
    if isinstance(value, (list, tuple)):
        return "-".join(_id_value(v) for v in value)
    return re.sub(r"[^A-Za-z0-9.+-]", "-", str(value))


def _check_values(file: Path, where: str, mapping: Any, *, lists: bool) -> dict[str, Any]:
    from redres_core.errors import ConfigError
    from redres_core.params import coerce

    if mapping is None:
        return {}
    if not isinstance(mapping, dict):
        raise GridError(f"{file}: '{where}' must be a mapping of parameter names")
    out: dict[str, Any] = {}
    for name, value in mapping.items():
        name = str(name)
        if lists:
            if not isinstance(value, list) or not value:
                raise GridError(f"{file}: {where}.{name} must be a non-empty list of values")
            values = value
        else:
            values = [value]
        for item in values:
            try:
                coerce(name, item)
            except ConfigError as err:
                raise GridError(f"{file}: {where}.{name}: {err}") from err
        out[name] = list(value) if lists else value
    return out


def load_grid(path: str | Path, *, extra_set: Mapping[str, Any] | None = None) -> Grid:
    """Read and check a grid file (scenario files exist, parameter names and values valid).

    Args:
        path: the grid YAML.
        extra_set: parameters added to the grid's ``set`` (``--set name:=value``).

    Raises:
        GridError: one line naming the file and what is wrong.
    """
    from redres_core.params import yaml_load

    file = Path(path)
    try:
        text = file.read_text(encoding="utf-8")
    except FileNotFoundError as err:
        raise GridError(f"grid file '{file}' does not exist") from err
    except OSError as err:
        raise GridError(f"grid file '{file}' cannot be read: {err.strerror}") from err
    try:
        doc = yaml_load(text)
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        line = f" at line {mark.line + 1}" if mark is not None else ""
        raise GridError(f"grid file '{file}' is not valid YAML{line}") from err
    if not isinstance(doc, dict):
        raise GridError(f"{file}: a grid file is a mapping with 'scenarios' and 'axes'")
    unknown = sorted(set(map(str, doc)) - GRID_KEYS)
    if unknown:
        raise GridError(f"{file}: unknown key(s) {', '.join(unknown)} (known: "
                        f"{', '.join(sorted(GRID_KEYS))})")
    raw_sc = doc.get("scenarios")
    if not isinstance(raw_sc, dict) or not raw_sc:
        raise GridError(f"{file}: 'scenarios' must map scenario names to params files")
    scenarios: dict[str, Path] = {}
    for name, rel in raw_sc.items():
        if not isinstance(rel, str):
            raise GridError(f"{file}: scenarios.{name} must be a file path")
        if not re.fullmatch(r"[A-Za-z0-9_.+-]+", str(name)):
            raise GridError(f"{file}: scenario name '{name}' must be file-name safe "
                            "(letters, digits, _ . + -)")
        sc_path = Path(rel) if Path(rel).is_absolute() else (file.parent / rel)
        if not sc_path.is_file():
            raise GridError(f"{file}: scenarios.{name}: scenario file '{sc_path}' does not "
                            "exist")
        scenarios[str(name)] = sc_path.resolve()
    axes = _check_values(file, "axes", doc.get("axes"), lists=True)
    fixed = _check_values(file, "set", doc.get("set"), lists=False)
    if extra_set:
        fixed.update(_check_values(file, "--set", dict(extra_set), lists=False))
    variants: list[Variant] = []
    raw_var = doc.get("variants") or []
    if not isinstance(raw_var, list):
        raise GridError(f"{file}: 'variants' must be a list")
    names = {BASE_VARIANT}
    for i, var in enumerate(raw_var):
        if not isinstance(var, dict) or not isinstance(var.get("name"), str):
            raise GridError(f"{file}: variants[{i}] must be a mapping with a 'name'")
        vname = var["name"]
        bad = sorted(set(map(str, var)) - VARIANT_KEYS)
        if bad:
            raise GridError(f"{file}: variants[{i}] ({vname}): unknown key(s) "
                            f"{', '.join(bad)} (known: {', '.join(sorted(VARIANT_KEYS))})")
        if vname in names or not re.fullmatch(r"[A-Za-z0-9_+-]+", vname):
            raise GridError(f"{file}: variants[{i}]: name '{vname}' is reserved, repeated "
                            "or not file-name safe")
        names.add(vname)
        vsc = var.get("scenarios")
        if vsc is not None:
            if not isinstance(vsc, list) or any(s not in scenarios for s in vsc):
                raise GridError(f"{file}: variants[{i}] ({vname}): 'scenarios' must list "
                                f"names of 'scenarios' ({', '.join(scenarios)})")
            vsc = tuple(vsc)
        variants.append(Variant(
            vname, _check_values(file, f"variants[{i}].axes", var.get("axes"), lists=True),
            _check_values(file, f"variants[{i}].set", var.get("set"), lists=False), vsc))
    return Grid(path=file.resolve(), name=str(doc.get("name") or file.stem),
                description=str(doc.get("description") or "").strip(),
                scenarios=scenarios, axes=axes, set=fixed, variants=variants)


def _combos(axes: Mapping[str, list[Any]]) -> list[tuple[tuple[str, Any], ...]]:
    names = list(axes)
    return [tuple(zip(names, combo)) for combo in product(*(axes[n] for n in names))]


def expand(grid: Grid) -> list[RunSpec]:
    """Every run of the grid: base runs, then each variant's, in a stable order.

    A variant takes the grid's axes with its own ``axes`` replacing (or adding) some, and
    its ``set`` on top of the grid's. Run ids are unique.

    Raises:
        GridError: two runs get the same id.
    """
    specs: list[RunSpec] = []
    runs: list[tuple[str, dict[str, list[Any]], dict[str, Any], tuple[str, ...] | None]] = [
        (BASE_VARIANT, grid.axes, grid.set, None)]
    for var in grid.variants:
        axes = dict(grid.axes)
        axes.update(var.axes)
        fixed = dict(grid.set)
        fixed.update(var.set)
        for name in var.set:
            axes.pop(name, None)              # a variant's set value wins over an axis
        runs.append((var.name, axes, fixed, var.scenarios))
    seen: set[str] = set()
    for vname, axes, fixed, only in runs:
        for scenario, sc_file in grid.scenarios.items():
            if only is not None and scenario not in only:
                continue
            for combo in _combos(axes):
                values = tuple((n, v) for n, v in fixed.items() if n not in dict(combo))
                values += combo
                parts = [scenario] + [f"{n}={_id_value(v)}" for n, v in combo]
                if vname != BASE_VARIANT:
                    parts.append(vname)
                rid = "_".join(parts)
                if rid in seen:
                    raise GridError(f"{grid.path}: two runs are both named '{rid}'")
                seen.add(rid)
                specs.append(RunSpec(rid, scenario, sc_file, vname, values))
    return specs


def validate_specs(grid: Grid, specs: Sequence[RunSpec]) -> list[dict[str, Any]]:
    """Resolve every run's parameters (and build each distinct model once).

    Returns:
        The resolved flat parameter dicts, in ``specs`` order.

    Raises:
        GridError: naming the grid file, the run and the parameter at fault.
    """
    from redres_core.errors import RedresError
    from redres_core.params import load_scenario
    from redres_core.sim import build

    out = []
    built: set[str] = set()
    for spec in specs:
        try:
            params = load_scenario(spec.scenario_file, spec.overrides())
            key = repr(sorted((k, repr(v)) for k, v in params.items()
                              if k.startswith("robot.") or k in ("q0", "path")))
            if key not in built:
                build(params)
                built.add(key)
        except RedresError as err:
            raise GridError(f"{grid.path}: run {spec.id}: {err}") from err
        out.append(params)
    return out


# ======================================================================================
# per-run metrics
# ======================================================================================


def reversals(x: np.ndarray, hysteresis: float) -> int:
    """Turning points of ``x`` whose swing exceeds ``hysteresis`` (zig-zag count)."""
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    if x.size < 2 or not hysteresis > 0:
        return 0
    count, direction, extreme = 0, 0, float(x[0])
    for value in x.tolist():
        if direction == 0:
            if value - extreme > hysteresis:
                direction, extreme = 1, value
            elif extreme - value > hysteresis:
                direction, extreme = -1, value
        elif direction > 0:
            if value > extreme:
                extreme = value
            elif extreme - value > hysteresis:
                count, direction, extreme = count + 1, -1, value
        else:
            if value < extreme:
                extreme = value
            elif value - extreme > hysteresis:
                count, direction, extreme = count + 1, 1, value
    return count


def _robust_range(x: np.ndarray) -> float:
    x = x[np.isfinite(x)]
    if not x.size:
        return 0.0
    lo, hi = np.percentile(x, [2.0, 98.0])
    return float(hi - lo)


def count_reversals(values: np.ndarray, *, floor: float = 0.0) -> int:
    """Reversals summed over the columns of ``values`` (hysteresis 10 % of each column's
    2-98 percentile range, at least ``floor``); columns that hardly move count 0."""
    total = 0
    for j in range(values.shape[1]):
        col = values[:, j]
        h = max(REVERSAL_FRACTION * _robust_range(col), floor)
        if h > 1e-12:
            total += reversals(col, h)
    return total


def literal_disagreement(params: Mapping[str, Any], q: np.ndarray, v: np.ndarray,
                         rd: np.ndarray, rd_dot: np.ndarray, rd_ddot: np.ndarray, *,
                         stride: int = DISAGREEMENT_STRIDE) -> float:
    """max_i ||tau_literal - tau_robust|| / max(||tau_robust||, 1 N m) over the states.

    Both evaluations of J# (:func:`redres_core.law.weighted_pinv`) on the same state and
    reference; inf as soon as the literal torque is not finite. Rows are every
    ``stride``-th plus the last; non-finite states are skipped.
    """
    from dataclasses import replace

    from redres_core.errors import RedresError
    from redres_core.law import LawConfig, Reference, compute_torque
    from redres_core.model import robot_from_params

    robot = robot_from_params(params)
    cfg = LawConfig.from_params(params)
    robust, literal = replace(cfg, pinv="robust"), replace(cfg, pinv="literal")
    n = q.shape[0]
    rows = sorted(set(range(0, n, max(stride, 1))) | ({n - 1} if n else set()))
    worst = 0.0
    for i in rows:
        if not (np.isfinite(q[i]).all() and np.isfinite(v[i]).all()
                and np.isfinite(rd[i]).all() and np.isfinite(rd_dot[i]).all()
                and np.isfinite(rd_ddot[i]).all()):
            continue
        ref = Reference(rd=rd[i], rd_dot=rd_dot[i], rd_ddot=rd_ddot[i])
        try:
            terms = robot.terms(q[i], v[i])
            a = compute_torque(terms, v[i], ref, robust).tau
            b = compute_torque(terms, v[i], ref, literal).tau
        except RedresError:
            return math.inf
        if not np.isfinite(a).all():
            continue
        if not np.isfinite(b).all():
            return math.inf
        d = float(np.linalg.norm(b - a) / max(float(np.linalg.norm(a)), 1.0))
        worst = max(worst, d)
    return worst


def exact_torque_error(params: Mapping[str, Any], q: np.ndarray, v: np.ndarray,
                       rd: np.ndarray, rd_dot: np.ndarray, rd_ddot: np.ndarray,
                       tau: np.ndarray, *, samples: int = EXACT_SAMPLES,
                       dps: int = EXACT_DPS) -> tuple[float, bool]:
    r"""max_i ||tau_i - tau_exact(state_i)|| / max(||tau_exact||, 1 N m) on sampled rows.

    ``tau_exact`` is the law with J# = M^(k-2) J^T (J M^(k-2) J^T)^-1 evaluated in
    ``dps``-digit arithmetic (mpmath: symmetric eigendecomposition of M, the power, the
    2x2 inverse) from the double-precision M, J, n, J'v of the state; the rest of the law
    (the PD, b = r'' - J'v + J M^-1 n, the damping y) is well conditioned and computed in
    double. ``tau`` are the torques the run actually commanded. Rows: ``samples`` evenly
    spaced plus the last three.

    Returns:
        (the max over the rows with a finite torque, whether a sampled row had a
        non-finite torque); (NaN, False) without mpmath.
    """
    try:
        import mpmath
    except ImportError:  # pragma: no cover - mpmath is in requirements.txt
        return math.nan, False
    from redres_core.law import LawConfig
    from redres_core.model import robot_from_params

    robot = robot_from_params(params)
    cfg = LawConfig.from_params(params)
    n = q.shape[0]
    if n == 0:
        return math.nan, False
    rows = sorted(set(np.linspace(0, n - 1, min(samples, n)).round().astype(int).tolist())
                  | set(range(max(n - 3, 0), n)))
    worst, nonfinite = 0.0, False
    ctx = mpmath.mp.clone()
    ctx.dps = dps
    p = cfg.k - 2.0
    for i in rows:
        if not (np.isfinite(q[i]).all() and np.isfinite(v[i]).all()
                and np.isfinite(rd[i]).all() and np.isfinite(rd_dot[i]).all()
                and np.isfinite(rd_ddot[i]).all()):
            continue
        if not np.isfinite(tau[i]).all():
            nonfinite = True
            continue
        terms = robot.terms(q[i], v[i])
        J = terms.J  # noqa: N806
        err = rd[i] - terms.r
        rdd = rd_ddot[i] + cfg.kd * (rd_dot[i] - J @ v[i]) + cfg.kp * err
        b = rdd - terms.dJv + J @ np.linalg.solve(terms.M, terms.nle)
        y = -cfg.kd_null * v[i] if cfg.damping else np.zeros_like(v[i])
        Mm = ctx.matrix(terms.M.tolist())  # noqa: N806
        Jm = ctx.matrix(J.tolist())  # noqa: N806
        w, U = ctx.eigsy(Mm)  # noqa: N806
        W = U * ctx.diag([wi ** p for wi in w]) * U.T  # noqa: N806
        Js = W * Jm.T * ctx.inverse(Jm * W * Jm.T)  # noqa: N806
        ym = ctx.matrix(y.tolist())
        exact = Mm * (ym + Js * (ctx.matrix(b.tolist()) - Jm * ym))
        ex = np.array([float(x) for x in exact])
        d = float(np.linalg.norm(tau[i] - ex) / max(float(np.linalg.norm(ex)), 1.0))
        worst = max(worst, d)
    return worst, nonfinite


def run_metrics(series: Any, *, rd_dot: np.ndarray | None = None,
                rd_ddot: np.ndarray | None = None) -> dict[str, Any]:
    """The study's metrics of one run (a :class:`redres_analysis.analysis.RunSeries`).

    :func:`redres_analysis.analysis.metrics` plus the extras of the module docstring;
    ``pinv_disagreement`` needs the reference's derivatives (NaN without them).
    """
    from redres_analysis.analysis import metrics, null_space_speeds

    out = dict(metrics(series))
    tau = series.tau
    good = np.isfinite(tau).all(axis=1) if tau.size else np.zeros(0, bool)
    ft = tau[good]
    out["tau_min"] = float(ft.min()) if ft.size else math.nan
    out["tau_max"] = float(ft.max()) if ft.size else math.nan
    norms = np.linalg.norm(ft, axis=1) if ft.size else np.zeros(0)
    rms = float(np.sqrt(np.mean(norms * norms))) if norms.size else 0.0
    out["peak_to_rms"] = float(norms.max() / rms) if rms > 0 else 0.0
    out["tau_reversals"] = count_reversals(ft) if ft.size else 0
    q = series.q[np.isfinite(series.q).all(axis=1)]
    out["q_reversals"] = count_reversals(q, floor=REVERSAL_Q_MIN) if q.size else 0
    t = series.t
    n = len(series)
    if n:
        duration = float(series.params.get("duration", t[-1])) + float(
            series.params.get("settle", 0.0))
        start = int(np.searchsorted(t, t[-1] - LATE_FRACTION * max(duration, 0.0)))
        late = slice(min(start, n - 1), n)
        speed = np.linalg.norm(series.v[late], axis=1)
        speed = speed[np.isfinite(speed)]
        ns = null_space_speeds(series, late)
        ns = ns[np.isfinite(ns)]
        out["late_speed_max"] = float(speed.max()) if speed.size else math.nan
        out["late_speed_rms"] = float(np.sqrt(np.mean(speed**2))) if speed.size else math.nan
        out["late_null_speed_rms"] = float(np.sqrt(np.mean(ns**2))) if ns.size else math.nan
        full = np.linalg.norm(series.v, axis=1)
        full = full[np.isfinite(full)]
        out["peak_speed"] = float(full.max()) if full.size else math.nan
    else:
        for key in ("late_speed_max", "late_speed_rms", "late_null_speed_rms", "peak_speed"):
            out[key] = math.nan
    cond = series.cond[np.isfinite(series.cond)] if series.cond.size else np.zeros(0)
    out["cond0"] = float(series.cond[0]) if series.cond.size else math.nan
    out["min_cond"] = float(cond.min()) if cond.size else math.nan
    out["diverged_reason"] = series.diverged_reason
    out["exact_error"] = out["exact_error_finite"] = math.nan
    if rd_dot is not None and rd_ddot is not None and n:
        out["pinv_disagreement"] = literal_disagreement(series.params, series.q, series.v,
                                                        series.rd, rd_dot, rd_ddot)
        if math.isfinite(out["max_cond"]) and out["max_cond"] > 1.0 / EPS:
            worst, nonfinite = exact_torque_error(series.params, series.q, series.v,
                                                  series.rd, rd_dot, rd_ddot, series.tau)
            out["exact_error_finite"] = worst
            out["exact_error"] = math.inf if nonfinite else worst
    else:
        out["pinv_disagreement"] = math.nan
    return out


# ======================================================================================
# running
# ======================================================================================

#: single-run figures: kind -> plots function name.
SINGLE_FIGURES = {"tau": "fig_tau", "joints": "fig_joints", "error": "fig_task_error",
                  "cond": "fig_cond", "path": "fig_path"}


def _render_single(series: Any, kinds: Iterable[str], fig_dir: Path, rid: str
                   ) -> dict[str, str]:
    from redres_analysis import plots

    out: dict[str, str] = {}
    for kind in kinds:
        fig = getattr(plots, SINGLE_FIGURES[kind])(series)
        name = f"{rid}__{kind}.png"
        plots.save(fig, fig_dir / name)
        out[kind] = name
    return out


def _row_base(spec: RunSpec, params: Mapping[str, Any], bag: Path, out_dir: Path
              ) -> dict[str, Any]:
    row: dict[str, Any] = {
        "id": spec.id, "scenario": spec.scenario, "variant": spec.variant,
        "path": params.get("path"), "gravity": bool(params["gravity"]),
        "damping": bool(params["damping"]), "k": float(params["k"]),
        "pinv": str(params["pinv"]), "duration": float(params["duration"]),
    }
    for name, value in spec.values:
        row.setdefault(name, value)
    row["bag"] = os.path.relpath(bag, out_dir)
    return row


def run_headless_task(task: Mapping[str, Any]) -> dict[str, Any]:
    """Worker: run one spec headless, write its bag, metrics and single-run figures.

    ``task``: ``spec`` (RunSpec), ``out`` (study folder), ``figures`` (kinds to draw).
    Returns the run's row; an ``error`` key (one line) if it could not be done.
    """
    from redres_core.params import load_scenario
    from redres_core.sim import run_headless

    from redres_analysis.analysis import series_from_run
    from redres_bag.headless import write_sim_bag

    spec: RunSpec = task["spec"]
    out_dir = Path(task["out"])
    bag = out_dir / "bags" / spec.id
    start = time.perf_counter()
    row: dict[str, Any] = {"id": spec.id, "scenario": spec.scenario, "variant": spec.variant}
    try:
        params = load_scenario(spec.scenario_file, spec.overrides())
        row = _row_base(spec, params, bag, out_dir)
        run = run_headless(params)
        row["sim_s"] = run.wall_s
        write_sim_bag(run, bag, scenario=spec.scenario)
        series = series_from_run(run, label=task.get("label") or spec.id)
        series.scenario = spec.scenario
        row.update(run_metrics(series, rd_dot=run.rd_dot, rd_ddot=run.rd_ddot))
        row["source"] = "sim"
        row["figures"] = _render_single(series, task.get("figures", ()),
                                        out_dir / "figures", spec.id)
    except Exception as err:  # noqa: BLE001 - one failed run must not stop the study
        row["error"] = f"{type(err).__name__}: {err}".splitlines()[0]
    row["run_s"] = time.perf_counter() - start
    return row


def _last_json_line(text: str) -> dict[str, Any] | None:
    for line in reversed(text.splitlines()):
        line = line.strip()
        if line.startswith("{"):
            try:
                obj = json.loads(line)
            except json.JSONDecodeError:
                continue
            if isinstance(obj, dict):
                return obj
    return None


def _bag_reference_derivatives(data: Any, t_ns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    ref = data.reference
    rd_dot = np.full((t_ns.size, 2), np.nan)
    rd_ddot = np.full((t_ns.size, 2), np.nan)
    if len(ref):
        order = np.argsort(ref.t_ns, kind="stable")
        st = ref.t_ns[order]
        idx = np.minimum(np.searchsorted(st, t_ns), st.size - 1)
        hit = st[idx] == t_ns
        rd_dot[hit] = ref.rd_dot[order[idx[hit]]]
        rd_ddot[hit] = ref.rd_ddot[order[idx[hit]]]
    return rd_dot, rd_ddot


def launch_command() -> list[str]:
    """The ``redres`` executable next to this Python (else ``python -m redres_cli.cli``)."""
    exe = Path(sys.executable).parent / "redres"
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "redres_cli.cli"]


def run_ros_task(task: Mapping[str, Any]) -> dict[str, Any]:
    """Run one spec through ``redres launch SCENARIO -p ... --out BAG --json``.

    The bag the launcher recorded is then read back and measured like a headless one.
    """
    from redres_core.params import load_scenario

    from redres_analysis.analysis import series_from_bag
    from redres_bag.bagio import read_bag

    spec: RunSpec = task["spec"]
    out_dir = Path(task["out"])
    bag = out_dir / "bags" / spec.id
    start = time.perf_counter()
    row: dict[str, Any] = {"id": spec.id, "scenario": spec.scenario, "variant": spec.variant}
    try:
        params = load_scenario(spec.scenario_file, spec.overrides())
        row = _row_base(spec, params, bag, out_dir)
        cmd = [*launch_command(), "launch", str(spec.scenario_file)]
        for override in spec.overrides():
            cmd += ["-p", override]
        cmd += ["--out", str(bag), "--json"]
        timeout = task.get("timeout") or (120.0 + 40.0 * (float(params["duration"])
                                                          + float(params["settle"])))
        env = dict(os.environ)
        env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout,
                              env=env, check=False)
        summary = _last_json_line(proc.stdout)
        if proc.returncode != 0 or summary is None:
            err_lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
            raise RedresError(f"redres launch exited {proc.returncode}: "
                                   f"{err_lines[-1] if err_lines else 'no output'}")
        row["sim_s"] = float(summary.get("wall_s") or math.nan)
        row["steps_per_s"] = summary.get("steps_per_s")
        data = read_bag(bag)
        series = series_from_bag(data, label=task.get("label") or spec.id)
        rd_dot, rd_ddot = _bag_reference_derivatives(data, series.t_ns)
        row.update(run_metrics(series, rd_dot=rd_dot, rd_ddot=rd_ddot))
        row["source"] = "launch"
        row["figures"] = _render_single(series, task.get("figures", ()),
                                        out_dir / "figures", spec.id)
    except subprocess.TimeoutExpired:
        row["error"] = f"redres launch timed out after {timeout:.0f} s"
    except Exception as err:  # noqa: BLE001
        row["error"] = f"{type(err).__name__}: {err}".splitlines()[0]
    row["run_s"] = time.perf_counter() - start
    return row


class Progress:
    """A one-line progress display on stderr (``\\r`` updates on a terminal, else a line
    per 10 %)."""

    def __init__(self, total: int, what: str, *, stream: TextIO | None = None,
                 enabled: bool = True) -> None:
        self.total, self.what, self.done = total, what, 0
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = enabled and total > 0
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.start = time.monotonic()
        self._last_decile = -1

    def step(self, note: str = "") -> None:
        """One more item done (``note``: what it was)."""
        self.done += 1
        if not self.enabled:
            return
        elapsed = time.monotonic() - self.start
        frac = self.done / self.total
        eta = elapsed / frac - elapsed if frac > 0 else 0.0
        width = 24
        bar = "#" * int(frac * width) + "-" * (width - int(frac * width))
        line = (f"redres study: {self.what} [{bar}] {self.done}/{self.total} "
                f"{elapsed:5.1f} s, eta {eta:4.0f} s  {note}")
        if self.tty:
            self.stream.write("\r" + line[:150].ljust(150))
            if self.done == self.total:
                self.stream.write("\n")
            self.stream.flush()
        else:
            decile = int(frac * 10)
            if decile != self._last_decile or self.done == self.total:
                self._last_decile = decile
                self.stream.write(line + "\n")
                self.stream.flush()


def run_grid(tasks: Sequence[dict[str, Any]], *, jobs: int, ros: bool = False,
             progress: Progress | None = None) -> list[dict[str, Any]]:
    """Run the tasks (headless in ``jobs`` processes, or ``redres launch`` one after the
    other with ``ros``); rows in task order."""
    rows: dict[str, dict[str, Any]] = {}

    def note(row: Mapping[str, Any]) -> str:
        return f"{row['id']}{' FAILED' if row.get('error') else ''}"

    if ros:
        for task in tasks:
            row = run_ros_task(task)
            rows[row["id"]] = row
            if progress:
                progress.step(note(row))
    elif jobs <= 1:
        for task in tasks:
            row = run_headless_task(task)
            rows[row["id"]] = row
            if progress:
                progress.step(note(row))
    else:
        pool = ProcessPoolExecutor(max_workers=jobs)
        try:
            futures: dict[Future[dict[str, Any]], dict[str, Any]] = {
                pool.submit(run_headless_task, t): t for t in tasks}
            pending = set(futures)
            while pending:
                done, pending = wait(pending, return_when=FIRST_COMPLETED)
                for fut in done:
                    try:
                        row = fut.result()
                    except Exception as err:  # noqa: BLE001 - e.g. a worker that died
                        spec = futures[fut]["spec"]
                        row = {"id": spec.id, "scenario": spec.scenario,
                               "variant": spec.variant,
                               "error": f"worker failed: {type(err).__name__}: {err}"}
                    rows[row["id"]] = row
                    if progress:
                        progress.step(note(row))
        except BaseException:
            # Ctrl-C: do not let the pool run the rest of the queue
            pool.shutdown(wait=False, cancel_futures=True)
            raise
        pool.shutdown(wait=True)
    return [rows[t["spec"].id] for t in tasks]


# ======================================================================================
# the metric table and the claims
# ======================================================================================


class MissingRuns(Exception):
    """A claim needs runs the grid does not have (its verdict is "not tested")."""

    def __init__(self, missing: Sequence[str]) -> None:
        super().__init__(", ".join(missing))
        self.missing = list(missing)


def run_key(scenario: str, gravity: bool, damping: bool, k: float, pinv: str = "robust"
            ) -> str:
    """``linear g=off d=off k=2 robust``: how a claim names a run it needs."""
    return (f"{scenario} gravity={'on' if gravity else 'off'} "
            f"damping={'on' if damping else 'off'} k={k:g} {pinv}")


class Table:
    """The grid's rows, looked up by (scenario, gravity, damping, k, pinv).

    Rows with an ``error`` are ignored (a claim that needs them is "not tested"). Where
    several rows match (extra axes), the first in grid order is used.
    """

    def __init__(self, rows: Iterable[Mapping[str, Any]]) -> None:
        self.rows = [dict(r) for r in rows if not r.get("error")]
        self._index: dict[tuple[Any, ...], dict[str, Any]] = {}
        for r in self.rows:
            key = (r["scenario"], bool(r["gravity"]), bool(r["damping"]), float(r["k"]),
                   str(r.get("pinv", "robust")))
            self._index.setdefault(key, r)

    def find(self, scenario: str, gravity: bool, damping: bool, k: float,
             pinv: str = "robust") -> dict[str, Any] | None:
        """The row, or None."""
        return self._index.get((scenario, bool(gravity), bool(damping), float(k), pinv))

    def need(self, *keys: tuple[Any, ...]) -> list[dict[str, Any]]:
        """The rows of ``keys`` ((scenario, gravity, damping, k[, pinv]) tuples).

        Raises:
            MissingRuns: naming every missing one.
        """
        found, missing = [], []
        for key in keys:
            row = self.find(*key)
            if row is None:
                missing.append(run_key(*key))
            else:
                found.append(row)
        if missing:
            raise MissingRuns(missing)
        return found

    def values(self, name: str) -> list[Any]:
        """Distinct values of column ``name`` in grid order."""
        return list(dict.fromkeys(r[name] for r in self.rows if name in r))


@dataclass
class Verdict:
    """The verdict on one claim.

    Attributes:
        id: e.g. ``4.2.1-a``; section: the seed's section; claim: what the seed says;
        criterion: the test applied; status: ``confirmed``, ``not confirmed`` or
        ``not tested``; numbers: (label, value, unit) measured values that decide it;
        detail: one or two sentences computed from the numbers; runs: ids used.
    """

    id: str
    section: str
    claim: str
    criterion: str
    status: str
    numbers: list[tuple[str, Any, str]] = field(default_factory=list)
    detail: str = ""
    runs: list[str] = field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        """JSON-friendly form."""
        return {"id": self.id, "section": self.section, "claim": self.claim,
                "criterion": self.criterion, "status": self.status,
                "numbers": [{"label": a, "value": _jsonable(b), "unit": c}
                            for a, b, c in self.numbers],
                "detail": self.detail, "runs": self.runs}


CONFIRMED, NOT_CONFIRMED, NOT_TESTED = "confirmed", "not confirmed", "not tested"
STATUSES = (CONFIRMED, NOT_CONFIRMED, NOT_TESTED)


@dataclass(frozen=True)
class Claim:
    """A claim of the seed and the function that judges it on a :class:`Table`."""

    id: str
    section: str
    claim: str
    criterion: str
    judge: Callable[[Table], tuple[bool | None, list[tuple[str, Any, str]], str, list[str]]]


CLAIMS: list[Claim] = []


def claim(id_: str, section: str, text: str, criterion: str) -> Callable[..., Any]:
    """Register a claim judge: ``judge(table) -> (ok, numbers, detail, run ids)``;
    ``ok`` None means not tested."""
    def deco(fn: Callable[[Table], Any]) -> Callable[[Table], Any]:
        CLAIMS.append(Claim(id_, section, text, criterion, fn))
        return fn
    return deco


def evaluate_claims(rows: Iterable[Mapping[str, Any]]) -> list[Verdict]:
    """One :class:`Verdict` per entry of :data:`CLAIMS`, computed from ``rows`` only."""
    table = rows if isinstance(rows, Table) else Table(rows)
    out = []
    for c in CLAIMS:
        try:
            ok, numbers, detail, used = c.judge(table)
            status = NOT_TESTED if ok is None else (CONFIRMED if ok else NOT_CONFIRMED)
        except MissingRuns as miss:
            status, numbers, used = NOT_TESTED, [], []
            detail = "the grid lacks the run(s) " + "; ".join(miss.missing)
        out.append(Verdict(c.id, c.section, c.claim, c.criterion, status, numbers, detail,
                           used))
    return out


# --- helpers of the judges ------------------------------------------------------------

LOW_K = (-1.0, 0.0)
GOOD_K = (1.0, 2.0)
SEED_K = (-1.0, 0.0, 1.0, 2.0)
MOVING = ("linear", "circular")


def exactness(row: Mapping[str, Any]) -> str:
    """Whether a run's torques are the law's: ``exact`` (within :data:`EXACT_TOL` of the
    high-precision law on every sampled state), ``inexact``, or ``unchecked`` (its cond
    stayed below 1/eps, or no check was made)."""
    err = row.get("exact_error", math.nan)
    try:
        err = float(err)
    except (TypeError, ValueError):
        return "unchecked"
    if math.isnan(err):
        return "unchecked"
    return "exact" if err <= EXACT_TOL else "inexact"


def _cause_text(row: Mapping[str, Any]) -> str:
    """Why a robust run that lost the path did so, from its exactness check."""
    kind = exactness(row)
    if kind == "exact":
        return (f"its torques match the {EXACT_DPS}-digit law to "
                f"{_fmt(float(row['exact_error']))} on every checked state (max cond "
                f"{_fmt(float(row['max_cond']))}), so this failure is the law's, not "
                "floating point's")
    if kind == "inexact":
        return (f"its torques differ from the {EXACT_DPS}-digit law by up to "
                f"{_fmt(float(row['exact_error']))}: floating point may be at fault")
    return "not checked against the high-precision law"


def followed(row: Mapping[str, Any]) -> bool:
    """The run did not diverge and kept the task error under :data:`TRACK_TOL`."""
    return (not row["diverged"]) and float(row["max_task_error"]) < TRACK_TOL


def _diverged_text(row: Mapping[str, Any]) -> str:
    return f"at t = {_fmt(float(row['t_end']))} s" if row["diverged"] else "no"


def _k(row: Mapping[str, Any]) -> str:
    return f"k={float(row['k']):g}"


def _peak(row: Mapping[str, Any]) -> float:
    return float(row["max_abs_tau"])


def _ids(rows: Iterable[Mapping[str, Any]]) -> list[str]:
    return [r["id"] for r in rows]


def _nontrivial_cells(table: Table) -> list[tuple[str, bool, bool]]:
    """(scenario, gravity, damping) cells where the task needs torque: all but the hold
    task without gravity (tau = 0 there for every k)."""
    cells = []
    for r in table.rows:
        cell = (r["scenario"], bool(r["gravity"]), bool(r["damping"]))
        if cell in cells or (r["scenario"] == "hold" and not r["gravity"]):
            continue
        if r["scenario"] in ("linear", "circular", "hold"):
            cells.append(cell)
    return cells


def _ratio(a: float, b: float) -> float:
    return a / b if b > 0 else math.inf


# --- section 4: special values of k ----------------------------------------------------

@claim("4-k0", "4",
       "k = 0 (minimum torque norm) leads to torque explosions/oscillations on long "
       "trajectories (whipping).",
       "On every moving-path cell without damping (linear, circular x gravity off/on), "
       "k = 0 has max|τ| ≥ 2× that of k = 2, or ≥ 2× its torque reversals.")
def _c_k0(t: Table) -> Any:
    nums, used, ok = [], [], True
    for sc in MOVING:
        for g in (False, True):
            k0, k2 = t.need((sc, g, False, 0.0), (sc, g, False, 2.0))
            rp = _ratio(_peak(k0), _peak(k2))
            rr = _ratio(k0["tau_reversals"], max(k2["tau_reversals"], 1))
            ok &= rp >= 2.0 or rr >= 2.0
            tag = f"{sc}, gravity {'on' if g else 'off'}"
            nums += [(f"{tag}: max|τ| k=0 / k=2", rp, "×"),
                     (f"{tag}: reversals k=0 / k=2", rr, "×")]
            used += _ids((k0, k2))
    return ok, nums, ("k = 0 needs markedly more torque or oscillates more than k = 2 on "
                      "every trajectory" if ok else
                      "on at least one trajectory k = 0 is within 2× of k = 2 on both "
                      "counts"), used


@claim("4-k0-short", "4",
       "k = 0 is typically good for short trajectories.",
       "Needs runs of one path at several trajectory lengths; the grid has one duration "
       "per path.")
def _c_k0_short(t: Table) -> Any:
    durations = t.values("duration")
    if len(durations) < 2:
        return None, [("durations in the grid", len(durations), "")], (
            "not tested: the grid runs every path at a single duration "
            f"({', '.join(f'{d:g} s' for d in durations)})"), []
    by_d = []
    for d in sorted(durations):
        rows = [r for r in t.rows if r["duration"] == d and r["k"] == 0.0
                and r["scenario"] in MOVING and r["pinv"] == "robust"]
        if rows:
            by_d.append((d, all(followed(r) for r in rows)))
    ok = bool(by_d) and by_d[0][1]
    return ok, [(f"k=0 followed at T = {d:g} s", int(f), "") for d, f in by_d], (
        "k = 0 follows every moving path at the shortest duration" if ok else
        "k = 0 fails at the shortest duration"), []


# --- 4.2.1 linear, no gravity ------------------------------------------------------------

SEED_RANGE = (-25.0, 15.0)


@claim("4.2.1-a", "4.2.1",
       "Linear path, no gravity: for k = 1 and k = 2 the torques keep in a small range "
       "[−25, 15] N·m.",
       "Every τ of the k = 1 and k = 2 runs (no damping) within [−25, 15] N·m widened by "
       "10 % of its width (read off a plot): [−29, 19] N·m.")
def _c_421a(t: Table) -> Any:
    lo, hi = SEED_RANGE
    pad = 0.1 * (hi - lo)
    rows = t.need(("linear", False, False, 1.0), ("linear", False, False, 2.0))
    nums, ok, strict, excess = [], True, True, 0.0
    for r in rows:
        nums += [(f"{_k(r)}: min τ", r["tau_min"], "N·m"), (f"{_k(r)}: max τ", r["tau_max"],
                                                            "N·m")]
        ok &= r["tau_min"] >= lo - pad and r["tau_max"] <= hi + pad and not r["diverged"]
        strict &= r["tau_min"] >= lo and r["tau_max"] <= hi
        excess = max(excess, lo - r["tau_min"], r["tau_max"] - hi)
    # the pad stays: with the t = 0 feed-forward the peak is the first torque, which still
    # leaves the strict range (docs/notes/issue8-timing-t0.md)
    nums.append(("largest excursion beyond [−25, 15]", excess, "N·m"))
    detail = ("the torques stay in the seed's range" + ("" if strict else
              " up to the plot-reading tolerance (strictly, they leave [−25, 15] by up "
              f"to {_fmt(excess)} N·m)") if ok else "the torques leave the seed's range")
    return ok, nums, detail, _ids(rows)


@claim("4.2.1-b", "4.2.1",
       "Linear path, no gravity: k = 0 and k = −1 show torque spikes, far above k = 1, 2.",
       "max|τ| of k = 0 and of k = −1 each ≥ 10× the larger max|τ| of k = 1, 2 "
       "(no damping); peak-to-rms of ||τ|| reported.")
def _c_421b(t: Table) -> Any:
    low = t.need(*(("linear", False, False, k) for k in LOW_K))
    good = t.need(*(("linear", False, False, k) for k in GOOD_K))
    ref = max(_peak(r) for r in good)
    nums = [(f"{_k(r)}: max|τ|", _peak(r), "N·m") for r in low + good]
    nums += [(f"{_k(r)}: max|τ| / max(k=1,2)", _ratio(_peak(r), ref), "×") for r in low]
    nums += [(f"{_k(r)}: peak-to-rms ||τ||", r["peak_to_rms"], "") for r in low + good]
    ok = all(_peak(r) >= 10.0 * ref for r in low)
    return ok, nums, ("both low k need more than ten times the torque of k = 1, 2" if ok
                      else "a low k stays within 10× of k = 1, 2"), _ids(low + good)


@claim("4.2.1-c", "4.2.1",
       "Linear path, no gravity: for k = 0 and k = −1 the spikes make τ jump over 4000 N·m.",
       "max|τ| > 4000 N·m for both k = 0 and k = −1 (no damping).")
def _c_421c(t: Table) -> Any:
    low = t.need(*(("linear", False, False, k) for k in LOW_K))
    nums = [(f"{_k(r)}: max|τ|", _peak(r), "N·m") for r in low]
    over = [r for r in low if _peak(r) > 4000.0]
    ok = len(over) == len(low)
    under = [f"{_k(r)} peaks at {_fmt(_peak(r))} N·m ({_fmt(_peak(r) / 4000.0 * 100)} % "
             "of 4000)" for r in low if r not in over]
    return ok, nums, ("both exceed 4000 N·m" if ok else "; ".join(under)), _ids(low)


# --- 4.2.2 linear, gravity --------------------------------------------------------------

@claim("4.2.2-a", "4.2.2",
       "Linear path with gravity: k = −1 and k = 0 lead to torques that oscillate and reach "
       "high values.",
       "No damping: torque reversals of k = −1 and of k = 0 each ≥ 2× the larger of k = 1, "
       "2, and their max|τ| above both k = 1 and k = 2.")
def _c_422a(t: Table) -> Any:
    low = t.need(*(("linear", True, False, k) for k in LOW_K))
    good = t.need(*(("linear", True, False, k) for k in GOOD_K))
    ref_rev = max(r["tau_reversals"] for r in good)
    ref_peak = max(_peak(r) for r in good)
    nums = [(f"{_k(r)}: τ reversals", r["tau_reversals"], "") for r in low + good]
    nums += [(f"{_k(r)}: max|τ|", _peak(r), "N·m") for r in low + good]
    osc = all(r["tau_reversals"] >= 2 * ref_rev for r in low)
    high = all(_peak(r) > ref_peak for r in low)
    parts = [f"{_k(r)}: {_fmt(_ratio(r['tau_reversals'], ref_rev))}× the reversals, "
             f"{_fmt(_ratio(_peak(r), ref_peak))}× the peak of k = 1, 2" for r in low]
    return osc and high, nums, "; ".join(parts), _ids(low + good)


@claim("4.2.2-b", "4.2.2",
       "Linear path with gravity: with high values of k (positive and negative) the path is "
       "not well followed (reconfigurations misalign the end effector).",
       "No damping, the grid's extreme k (k = −3 and k = 20, robust J#): each diverges or "
       "has max task error ≥ 1 cm, while k = 0, 1, 2 all follow (< 1 cm, no divergence).")
def _c_422b(t: Table) -> Any:
    high = t.need(("linear", True, False, -3.0), ("linear", True, False, 20.0))
    mid = t.need(*(("linear", True, False, k) for k in (0.0, 1.0, 2.0)))
    nums = []
    for r in high + mid:
        nums.append((f"{_k(r)}: max task error", r["max_task_error"], "m"))
        nums.append((f"{_k(r)}: diverged", _diverged_text(r), ""))
    ok = all(not followed(r) for r in high) and all(followed(r) for r in mid)
    detail = ("both extreme k lose the path, k = 0, 1, 2 keep it" if ok else
              "the extreme k and the middle k are not separated as claimed")
    for r in high:
        if not followed(r) and exactness(r) != "unchecked":
            nums.append((f"{_k(r)}: max cond(J M^(k−2) Jᵀ)", r["max_cond"], ""))
            nums.append((f"{_k(r)}: torque error vs the {EXACT_DPS}-digit law",
                         r["exact_error"], ""))
            detail += f"; the {_k(r)} run: {_cause_text(r)}"
    return ok, nums, detail, _ids(high + mid)


@claim("4.2.2-c", "4.2.2",
       "Linear path with gravity: the oscillations (of τ and of the joints) are what the "
       "damping term fixes.",
       "For each k in {−1, 0, 1, 2}: torque and joint reversals with damping below those "
       "without.")
def _c_422c(t: Table) -> Any:
    nums, used, ok = [], [], True
    for k in SEED_K:
        off, on = t.need(("linear", True, False, k), ("linear", True, True, k))
        nums += [(f"k={k:g}: τ reversals off → on", f"{off['tau_reversals']} → "
                  f"{on['tau_reversals']}", ""),
                 (f"k={k:g}: q reversals off → on", f"{off['q_reversals']} → "
                  f"{on['q_reversals']}", "")]
        ok &= on["tau_reversals"] < off["tau_reversals"] and \
            on["q_reversals"] < off["q_reversals"]
        used += _ids((off, on))
    return ok, nums, ("damping cuts both reversal counts for every k" if ok else
                      "for some k damping does not reduce the reversals"), used


# --- 4.3/4.4 circle ----------------------------------------------------------------------

@claim("4.4-a", "4.3–4.4",
       "Circular path, no gravity: τ is smooth and for k = 1, 2 stays low, while k = 0 and "
       "k = −1 show spikes and reach high values.",
       "No damping: max|τ| of k = 0 and of k = −1 each ≥ 5× the larger of k = 1, 2, and "
       "their peak-to-rms of ||τ|| ≥ 3 (a spike, not a sustained level).")
def _c_44a(t: Table) -> Any:
    low = t.need(*(("circular", False, False, k) for k in LOW_K))
    good = t.need(*(("circular", False, False, k) for k in GOOD_K))
    ref = max(_peak(r) for r in good)
    nums = [(f"{_k(r)}: max|τ|", _peak(r), "N·m") for r in low + good]
    nums += [(f"{_k(r)}: peak-to-rms ||τ||", r["peak_to_rms"], "") for r in low + good]
    high = all(_peak(r) >= 5.0 * ref for r in low)
    spiky = all(r["peak_to_rms"] >= 3.0 for r in low)
    parts = [f"{_k(r)} peaks at {_fmt(_ratio(_peak(r), ref))}× k = 1, 2 "
             f"(peak-to-rms {_fmt(r['peak_to_rms'])})" for r in low]
    return high and spiky, nums, "; ".join(parts), _ids(low + good)


@claim("4.4.1-a", "4.4.1",
       "Circular path with gravity: τ and the joints show an oscillatory trend.",
       "No damping: for every k in {−1, 0, 1, 2} more torque reversals with gravity than "
       "without.")
def _c_441a(t: Table) -> Any:
    nums, used, ok = [], [], True
    for k in SEED_K:
        g0, g1 = t.need(("circular", False, False, k), ("circular", True, False, k))
        nums.append((f"k={k:g}: τ reversals gravity off → on",
                     f"{g0['tau_reversals']} → {g1['tau_reversals']}", ""))
        nums.append((f"k={k:g}: q reversals gravity off → on",
                     f"{g0['q_reversals']} → {g1['q_reversals']}", ""))
        ok &= g1["tau_reversals"] > g0["tau_reversals"]
        used += _ids((g0, g1))
    return ok, nums, ("gravity adds torque oscillations for every k" if ok else
                      "for some k gravity does not add oscillations"), used


@claim("4.4.1-b", "4.4.1",
       "Circular path with gravity: in all the results (k = −1, 0, 1, 2) the robot follows "
       "the circle despite the oscillations.",
       "No damping: every k in {−1, 0, 1, 2} runs to the end with max task error < 1 cm.")
def _c_441b(t: Table) -> Any:
    rows = t.need(*(("circular", True, False, k) for k in SEED_K))
    nums = [(f"{_k(r)}: max task error", r["max_task_error"], "m") for r in rows]
    nums += [(f"{_k(r)}: diverged", _diverged_text(r), "") for r in rows]
    ok = all(followed(r) for r in rows)
    return ok, nums, ("all four follow the circle" if ok else
                      "not every k follows the circle"), _ids(rows)


# --- 5 damping --------------------------------------------------------------------------

@claim("5-a", "5",
       "Holding the end effector is trivial without gravity.",
       "Hold task without gravity: max|τ| and max|q̇| ≤ 1e-9 for every k and damping "
       "setting in the grid.")
def _c_5a(t: Table) -> Any:
    rows = [r for r in t.rows if r["scenario"] == "hold" and not r["gravity"]
            and r["pinv"] == "robust"]
    if not rows:
        raise MissingRuns(["hold gravity=off (any k)"])
    worst_tau = max(_peak(r) for r in rows)
    worst_v = max(float(r["max_abs_qdot"]) for r in rows)
    ok = worst_tau <= 1e-9 and worst_v <= 1e-9
    return ok, [("runs", len(rows), ""), ("largest max|τ|", worst_tau, "N·m"),
                ("largest max|q̇|", worst_v, "rad/s")], (
        "the arm stays still with zero torque" if ok else "the arm moves"), _ids(rows)


@claim("5-b", "5",
       "Hold task with gravity, k = 2, no damping: the end effector stays on the point but "
       "the joints keep moving (self-motion).",
       "Over the last 20 % of the run: max ||q̇|| ≥ 50 % of the run's peak and ≥ 0.1 rad/s, "
       "rms self-motion speed ||(I − J⁺J)q̇|| ≥ 90 % of the rms joint speed, max task "
       "error < 1 cm.")
def _c_5b(t: Table) -> Any:
    (r,) = t.need(("hold", True, False, 2.0))
    late, peak = r["late_speed_max"], r["peak_speed"]
    share = _ratio(r["late_null_speed_rms"], r["late_speed_rms"])
    ok = (followed(r) and late >= 0.5 * peak and late >= 0.1 and share >= 0.9)
    return ok, [("late max ||q̇||", late, "rad/s"), ("peak ||q̇||", peak, "rad/s"),
                ("late self-motion / joint speed (rms)", share, ""),
                ("max task error", r["max_task_error"], "m")], (
        "the joints keep moving in the null space while the point is held" if ok else
        "the self-motion does not persist as claimed"), [r["id"]]


@claim("5-c", "5",
       "Hold task with gravity, k = 2: the damping term completely eliminates the "
       "oscillations.",
       "With damping: late max ||q̇|| ≤ 5 % of the undamped run's, and at most 2 torque "
       "and 2 joint reversals over the run (one transient, no oscillation).")
def _c_5c(t: Table) -> Any:
    off, on = t.need(("hold", True, False, 2.0), ("hold", True, True, 2.0))
    ratio = _ratio(on["late_speed_max"], off["late_speed_max"])
    ok = (ratio <= 0.05 and on["tau_reversals"] <= 2 and on["q_reversals"] <= 2
          and followed(on))
    return ok, [("late max ||q̇|| damping on / off", ratio, "×"),
                ("late max ||q̇|| on", on["late_speed_max"], "rad/s"),
                ("late max ||q̇|| off", off["late_speed_max"], "rad/s"),
                ("τ reversals off → on", f"{off['tau_reversals']} → {on['tau_reversals']}",
                 ""),
                ("q reversals off → on", f"{off['q_reversals']} → {on['q_reversals']}", "")
                ], ("the damped run settles without oscillating" if ok else
                    "oscillations remain with damping"), _ids((off, on))


# --- 6 conclusions ------------------------------------------------------------------------

@claim("6-a", "6",
       "Gravity affects the torque oscillations a lot.",
       "No damping, linear and circular paths, k in {−1, 0, 1, 2}: more torque reversals "
       "with gravity than without in every case.")
def _c_6a(t: Table) -> Any:
    nums, used, count, total = [], [], 0, 0
    for sc in MOVING:
        for k in SEED_K:
            g0, g1 = t.need((sc, False, False, k), (sc, True, False, k))
            nums.append((f"{sc} k={k:g}: τ reversals off → on",
                         f"{g0['tau_reversals']} → {g1['tau_reversals']}", ""))
            count += g1["tau_reversals"] > g0["tau_reversals"]
            total += 1
            used += _ids((g0, g1))
    nums.insert(0, ("cases with more reversals under gravity", f"{count}/{total}", ""))
    return count == total, nums, f"{count} of {total} cases", used


@claim("6-b", "6",
       "With gravity, high torques are reached (although the path is followed).",
       "No damping, linear and circular paths, k in {−1, 0, 1, 2}: max|τ| with gravity "
       "above that without in every case, and every gravity run follows the path.")
def _c_6b(t: Table) -> Any:
    nums, used, higher, fol, total = [], [], 0, 0, 0
    lower = []
    for sc in MOVING:
        for k in SEED_K:
            g0, g1 = t.need((sc, False, False, k), (sc, True, False, k))
            nums.append((f"{sc} k={k:g}: max|τ| gravity on / off",
                         _ratio(_peak(g1), _peak(g0)), "×"))
            higher += _peak(g1) > _peak(g0)
            if _peak(g1) <= _peak(g0):
                lower.append(f"{sc} k={k:g}")
            fol += followed(g1)
            total += 1
            used += _ids((g0, g1))
    nums.insert(0, ("cases with higher max|τ| under gravity", f"{higher}/{total}", ""))
    nums.insert(1, ("gravity runs that follow the path", f"{fol}/{total}", ""))
    detail = f"higher peak in {higher} of {total} cases"
    if lower:
        detail += " (lower with gravity: " + ", ".join(lower) + ")"
    return higher == total and fol == total, nums, detail, used


@claim("6-c", "6",
       "The more complex the environment, the more important the damping term.",
       "Geometric mean over linear/circular and k in {−1, 0, 1, 2} of the torque-reversal "
       "ratio (damping off / on) larger with gravity than without.")
def _c_6c(t: Table) -> Any:
    means, nums, used = {}, [], []
    for g in (False, True):
        logs = []
        for sc in MOVING:
            for k in SEED_K:
                off, on = t.need((sc, g, False, k), (sc, g, True, k))
                logs.append(math.log(max(off["tau_reversals"], 1) /
                                     max(on["tau_reversals"], 1)))
                used += _ids((off, on))
        means[g] = math.exp(sum(logs) / len(logs))
        nums.append((f"gravity {'on' if g else 'off'}: reversals off / on (geo. mean)",
                     means[g], "×"))
    ok = means[True] > means[False]
    return ok, nums, (f"damping removes {_fmt(means[True])}× the reversals with gravity, "
                      f"{_fmt(means[False])}× without"), used


def _rank_cells(t: Table, ks: Sequence[float], cells: Sequence[tuple[str, bool, bool]]
                ) -> tuple[dict[float, list[int]], list[str]]:
    """Rank of each k per cell: runs that do not follow the path last (by how long they
    lasted), the rest by max|τ|."""
    ranks: dict[float, list[int]] = {k: [] for k in ks}
    used: list[str] = []
    for sc, g, d in cells:
        rows = t.need(*((sc, g, d, k) for k in ks))
        used += _ids(rows)
        order = sorted(rows, key=lambda r: (not followed(r), -float(r["t_end"])
                                            if not followed(r) else _peak(r)))
        for pos, r in enumerate(order, start=1):
            ranks[float(r["k"])].append(pos)
    return ranks, used


@claim("6-d", "6",
       "Of the four values shown, k = 2 is the preferred one and k = −1 the worst.",
       "Over every grid cell where the task needs torque (all but hold without gravity), "
       "rank k in {−1, 0, 1, 2} per cell (runs that lose the path last, the others by "
       "max|τ|): k = 2 has the best mean rank, k = −1 the worst.")
def _c_6d(t: Table) -> Any:
    cells = _nontrivial_cells(t)
    if not cells:
        raise MissingRuns(["any cell with gravity or a moving path"])
    ranks, used = _rank_cells(t, SEED_K, cells)
    mean = {k: sum(v) / len(v) for k, v in ranks.items()}
    best = min(mean, key=lambda k: (mean[k], k != 2.0))
    worst = max(mean, key=lambda k: (mean[k], k == -1.0))
    nums = [(f"k={k:g}: mean rank", mean[k], "") for k in SEED_K]
    nums.append(("cells", len(cells), ""))
    firsts = {k: sum(1 for p in v if p == 1) for k, v in ranks.items()}
    nums += [(f"k={k:g}: cells ranked first", firsts[k], "") for k in SEED_K]
    ok = best == 2.0 and worst == -1.0 and mean[2.0] < min(mean[k] for k in SEED_K
                                                           if k != 2.0)
    return ok, nums, (f"best mean rank k = {best:g}, worst k = {worst:g}"), used


@claim("6-e", "6",
       "More negative values of k (k = −3) cannot lead to acceptable results.",
       "In every cell where the task needs torque, k = −3 diverges, loses the path "
       "(≥ 1 cm), or needs ≥ 100× the max|τ| of k = 2.")
def _c_6e(t: Table) -> Any:
    cells = _nontrivial_cells(t)
    if not cells:
        raise MissingRuns(["any cell with gravity or a moving path"])
    nums, used, bad = [], [], 0
    for sc, g, d in cells:
        m3, k2 = t.need((sc, g, d, -3.0), (sc, g, d, 2.0))
        fail = (not followed(m3)) or _peak(m3) >= 100.0 * _peak(k2)
        bad += fail
        what = (f"diverged at {_fmt(m3['t_end'])} s" if m3["diverged"] else
                f"max|τ| {_fmt(_ratio(_peak(m3), _peak(k2)))}× k=2, error "
                f"{_fmt(m3['max_task_error'])} m")
        nums.append((f"{sc} g={'on' if g else 'off'} d={'on' if d else 'off'}", what, ""))
        used += _ids((m3, k2))
    nums.insert(0, ("cells where k = −3 is unacceptable", f"{bad}/{len(cells)}", ""))
    return bad == len(cells), nums, f"k = −3 unacceptable in {bad} of {len(cells)} cells", used


@claim("6-f", "6",
       "High k (k = 20), in the simplest setting (no gravity, linear path): τ looks normal "
       "but the robot does not follow the trajectory at any moment.",
       "The law itself (robust J#), linear path, no gravity, no damping: the claim holds if "
       "the k = 20 run diverges or its max task error is ≥ 1 cm.")
def _c_6f(t: Table) -> Any:
    (rob, k2) = t.need(("linear", False, False, 20.0), ("linear", False, False, 2.0))
    nums = [("k=20 robust: max task error", rob["max_task_error"], "m"),
            ("k=20 robust: max|τ|", _peak(rob), "N·m"),
            ("k=2: max|τ|", _peak(k2), "N·m"),
            ("k=20 robust: diverged", _diverged_text(rob), "")]
    used = _ids((rob, k2))
    lit = t.find("linear", False, False, 20.0, "literal")
    if lit is not None:
        nums += [("k=20 literal: diverged", _diverged_text(lit), ""),
                 ("k=20 literal: max task error", lit["max_task_error"], "m")]
        used.append(lit["id"])
    ok = not followed(rob)
    detail = ("the robust k = 20 run loses the path too" if ok else
              "the law with k = 20 follows the path with torques like k = 2's")
    if lit is not None and not followed(lit):
        detail += ("; only the literal evaluation of J# fails (see 6-f*)" if not ok else
                   "; the literal evaluation fails as well")
    return ok, nums, detail, used


@claim("6-f*", "6",
       "The seed's k = 20 result comes from floating point, not from the law: the literal "
       "J# = M^18 Jᵀ (J M^18 Jᵀ)⁻¹ inverts a matrix with cond ~1e25 ≫ 1/eps.",
       "Every literal k = 20 run (on a task that needs torque) stops within 10 ms; its "
       "cond(J M^(k−2) Jᵀ) at t = 0 is ≥ 1e3/eps; its finite torques are ≥ 10 % off the "
       "law evaluated in 60-digit arithmetic on the same states, while every robust "
       "k = 20 run's torques are within 1e-9 of it; the literal and robust torques on the "
       "same states agree (rel. diff ≤ 1e-6) in every robust run with k ≤ 2 that does not "
       "diverge and disagree "
       "(≥ 1) in the robust k = 20 run of the seed's setting.")
def _c_6f_star(t: Table) -> Any:
    all_lits = [r for r in t.rows if r["pinv"] == "literal" and float(r["k"]) == 20.0]
    # where the task needs no torque (hold without gravity), J# multiplies a zero vector:
    # even a garbage J# gives tau = 0, so those runs say nothing about J#
    lits = [r for r in all_lits if r["diverged"] or _peak(r) > 0.0]
    if not lits:
        raise MissingRuns(["any run with k=20 pinv=literal on a task that needs torque"])
    (rob,) = t.need(("linear", False, False, 20.0))
    fast = [r for r in lits if r["diverged"] and r["t_end"] <= 0.010]
    worst_t = max(float(r["t_end"]) for r in lits)
    min_cond0 = min(float(r["cond0"]) for r in lits)
    # a diverging run's last states (|tau| ~ 1e6, cond ~ 1e9) test the literal formula at
    # its own accuracy limit (cond * eps), not the law: the claim is about runs that track
    low_all = [r for r in t.rows if r["pinv"] == "robust" and float(r["k"]) <= 2.0
               and math.isfinite(float(r.get("pinv_disagreement", math.nan)))]
    low = [r for r in low_all if not r["diverged"]]
    worst_low = max((float(r["pinv_disagreement"]) for r in low), default=math.nan)
    worst_low_all = max((float(r["pinv_disagreement"]) for r in low_all), default=math.nan)
    dis20 = float(rob.get("pinv_disagreement", math.nan))
    lit_err = [float(r.get("exact_error_finite", math.nan)) for r in lits]
    lit_err_min = min((e for e in lit_err if not math.isnan(e)), default=math.nan)
    robs20 = [r for r in t.rows if r["pinv"] == "robust" and float(r["k"]) == 20.0
              and not math.isnan(float(r.get("exact_error", math.nan)))]
    rob_err_max = max((float(r["exact_error"]) for r in robs20), default=math.nan)
    nums = [("literal k=20 runs stopped within 10 ms", f"{len(fast)}/{len(lits)}", ""),
            ("literal k=20 runs left out (task needs no torque)", len(all_lits) - len(lits),
             ""),
            ("latest stop of a literal k=20 run", worst_t, "s"),
            ("smallest cond(J M^18 Jᵀ) at t = 0", min_cond0, ""),
            ("1/eps", 1.0 / EPS, ""),
            ("largest literal/robust disagreement, robust runs with k ≤ 2 that do not "
             "diverge", worst_low, ""),
            ("the same, diverging runs included", worst_low_all, ""),
            ("literal/robust disagreement, robust k=20 (linear, no gravity)", dis20, ""),
            ("robust k=20 (linear, no gravity): max task error", rob["max_task_error"], "m"),
            (f"smallest error of a literal k=20 run's finite torques vs the {EXACT_DPS}-digit "
             "law", lit_err_min, ""),
            (f"largest error of a robust k=20 run's torques vs the {EXACT_DPS}-digit law "
             f"({len(robs20)} runs)", rob_err_max, "")]
    ok = (len(fast) == len(lits) and min_cond0 >= 1e3 / EPS and bool(low)
          and worst_low <= AGREE_TOL and dis20 >= 1.0
          and lit_err_min >= 0.1 and bool(robs20) and rob_err_max <= EXACT_TOL)
    return ok, nums, ("the literal evaluation breaks down within milliseconds while the "
                      "same law evaluated robustly follows the path; for k ≤ 2 both "
                      "evaluations agree" if ok else
                      "the numbers do not single out floating point as the cause"), \
        _ids(lits) + [rob["id"]]


# ======================================================================================
# which k
# ======================================================================================


@dataclass
class KScore:
    """Grid-wide figures of one k (robust J#, cells where the task needs torque)."""

    k: float
    cells: int
    failures: int
    mean_rank: float
    firsts: int
    geo_peak_ratio: float
    max_peak_ratio: float
    worst_peak: float
    worst_error: float
    worst_qdot: float
    failed_cells: list[str]


def recommend_k(rows: Iterable[Mapping[str, Any]]) -> tuple[list[KScore], str]:
    """Rank every k of the grid (robust runs) over the cells where the task needs torque.

    Order: fewest failures (diverged or task error ≥ 1 cm), then best mean rank of max|τ|
    (failures ranked last in each cell), then the geometric mean over cells of
    max|τ| / the cell's best max|τ|.

    Returns:
        The scores in recommended order, and a paragraph saying which k and why.
    """
    t = rows if isinstance(rows, Table) else Table(rows)
    ks = sorted({float(r["k"]) for r in t.rows if r["pinv"] == "robust"})
    cells = [c for c in _nontrivial_cells(t)
             if all(t.find(*c, k) is not None for k in ks)]
    if not ks or not cells:
        return [], "The grid has no complete cell to rank k on."
    ranks, _ = _rank_cells(t, ks, cells)
    scores = []
    for k in ks:
        rws = [t.find(*c, k) for c in cells]
        best = {c: min(_peak(t.find(*c, kk)) for kk in ks) for c in cells}
        logs = [math.log(max(_peak(r), 1e-12) / max(best[c], 1e-12))
                for c, r in zip(cells, rws)]
        fails = [f"{c[0]} g={'on' if c[1] else 'off'} d={'on' if c[2] else 'off'}"
                 for c, r in zip(cells, rws) if not followed(r)]
        scores.append(KScore(
            k=k, cells=len(cells), failures=len(fails),
            mean_rank=sum(ranks[k]) / len(ranks[k]),
            firsts=sum(1 for p in ranks[k] if p == 1),
            geo_peak_ratio=math.exp(sum(logs) / len(logs)),
            max_peak_ratio=math.exp(max(logs)),
            worst_peak=max(_peak(r) for r in rws),
            worst_error=max(float(r["max_task_error"]) for r in rws),
            worst_qdot=max(float(r["max_abs_qdot"]) for r in rws),
            failed_cells=fails))
    scores.sort(key=lambda s: (s.failures, s.mean_rank, s.geo_peak_ratio))
    top = scores[0]
    text = (f"Use k = {top.k:g}. Over the {top.cells} cells of the grid where the task "
            f"needs torque it lost the path in {top.failures} of them; ranked against all "
            f"{len(ks)} values of k by max|τ| in each cell (1 = smallest, runs that lose "
            f"the path last) it averages {_fmt(top.mean_rank)} (first in {top.firsts} "
            f"cells); on geometric mean it needs {_fmt(top.geo_peak_ratio)}× the smallest "
            f"peak torque of its cell and never more than {_fmt(top.max_peak_ratio)}×, at "
            f"worst {_fmt(top.worst_peak)} N·m, with a task error of at most "
            f"{_fmt(top.worst_error)} m.")
    if len(scores) > 1:
        nxt = scores[1]
        text += (f" Runner-up: k = {nxt.k:g} ({nxt.failures} failures, mean rank "
                 f"{_fmt(nxt.mean_rank)}, {_fmt(nxt.geo_peak_ratio)}× the best peak).")
    better = [s for s in scores[1:] if s.mean_rank < top.mean_rank]
    if better:
        text += " Better mean rank but failures: " + ", ".join(
            f"k = {s.k:g} ({_fmt(s.mean_rank)})" for s in better) + "."
    bad = [s for s in scores if s.failures]
    if bad:
        text += " Ruled out by failures: " + "; ".join(
            f"k = {s.k:g} ({s.failures}/{s.cells}: {', '.join(s.failed_cells)})"
            for s in bad) + "."
    checked = [r for r in t.rows if r["pinv"] == "robust" and not followed(r)
               and exactness(r) != "unchecked"
               and (r["scenario"], bool(r["gravity"]), bool(r["damping"])) in cells]
    for r in checked:
        text += (f" k = {float(r['k']):g} in {r['scenario']} "
                 f"g={'on' if r['gravity'] else 'off'} d={'on' if r['damping'] else 'off'}: "
                 f"{_cause_text(r)}.")
    return scores, text


# ======================================================================================
# figures of the report
# ======================================================================================


@dataclass
class FigureGroup:
    """A block of the report re-making a set of the seed's figures."""

    title: str
    seed: str
    text: str
    single: list[tuple[tuple[Any, ...], list[str]]]       # (run key, kinds)
    overlays: list[tuple[str, str, list[tuple[tuple[Any, ...], str]]]] = field(
        default_factory=list)                               # (file stem, kind, [(key, label)])


def figure_groups() -> list[FigureGroup]:
    """The seed's figures (sections 4-6) as run keys (scenario, gravity, damping, k, pinv)."""
    def per_k(sc: str, g: bool) -> list[tuple[tuple[Any, ...], list[str]]]:
        return [((sc, g, False, k, "robust"), ["tau", "joints"]) for k in SEED_K]

    def err_overlay(stem: str, sc: str, g: bool) -> tuple[str, str, list[Any]]:
        return (stem, "overlay_error", [((sc, g, False, k, "robust"), f"k = {k:g}")
                                        for k in SEED_K])

    return [
        FigureGroup("Linear path, no gravity", "seed §4.2.1, figures 8–15",
                    "τ(t) and q(t) for k = −1, 0, 1, 2 (no damping), then the task errors "
                    "overlaid.", per_k("linear", False),
                    [err_overlay("linear_nogravity_error", "linear", False)]),
        FigureGroup("Linear path, with gravity", "seed §4.2.2, figures 16–23",
                    "τ(t) and q(t) for k = −1, 0, 1, 2 (no damping), then the task errors.",
                    per_k("linear", True),
                    [err_overlay("linear_gravity_error", "linear", True)]),
        FigureGroup("Circular path, no gravity", "seed §4.4, figures 27–34",
                    "τ(t) and q(t) for k = −1, 0, 1, 2 (no damping), then the task errors.",
                    per_k("circular", False),
                    [err_overlay("circular_nogravity_error", "circular", False)]),
        FigureGroup("Circular path, with gravity", "seed §4.4.1, figures 35–42",
                    "τ(t) and q(t) for k = −1, 0, 1, 2 (no damping), the task errors, and "
                    "the end-effector path of k = −1.",
                    per_k("circular", True) + [(("circular", True, False, -1.0, "robust"),
                                                ["path"])],
                    [err_overlay("circular_gravity_error", "circular", True)]),
        FigureGroup("Hold task against gravity, without and with damping",
                    "seed §5, figures 43–46",
                    "k = 2: τ(t) and q(t) without damping, then with damping, then both "
                    "torques overlaid.",
                    [(("hold", True, False, 2.0, "robust"), ["tau", "joints"]),
                     (("hold", True, True, 2.0, "robust"), ["tau", "joints"])],
                    [("hold_damping_tau", "overlay_tau",
                      [(("hold", True, False, 2.0, "robust"), "damping off"),
                       (("hold", True, True, 2.0, "robust"), "damping on")])]),
        FigureGroup("k = −3", "seed §6, figures 47–48",
                    "Linear path, no gravity, no damping.",
                    [(("linear", False, False, -3.0, "robust"), ["tau", "joints"])]),
        FigureGroup("k = 20: literal vs robust evaluation of J#", "seed §6, figures 49–50",
                    "Linear path, no gravity, no damping. The literal evaluation (the seed's "
                    "formula) first: τ, q and task error until it stops; then the robust "
                    "evaluation of the same law: τ, q, and the condition number of "
                    "J M^18 Jᵀ along the run (compare with 1/eps ≈ 4.5e15).",
                    [(("linear", False, False, 20.0, "literal"), ["tau", "joints", "error"]),
                     (("linear", False, False, 20.0, "robust"), ["tau", "joints", "cond"])]),
    ]


def _spec_key(spec: RunSpec, params: Mapping[str, Any]) -> tuple[Any, ...]:
    return (spec.scenario, bool(params["gravity"]), bool(params["damping"]),
            float(params["k"]), str(params["pinv"]))


def single_figure_plan(specs: Sequence[RunSpec], params: Sequence[Mapping[str, Any]]
                       ) -> dict[str, list[str]]:
    """Run id -> figure kinds to draw in its worker (first run of each key)."""
    first: dict[tuple[Any, ...], str] = {}
    for spec, p in zip(specs, params):
        first.setdefault(_spec_key(spec, p), spec.id)
    plan: dict[str, list[str]] = {}
    for group in figure_groups():
        for key, kinds in group.single:
            rid = first.get(key)
            if rid is not None:
                have = plan.setdefault(rid, [])
                have += [kd for kd in kinds if kd not in have]
    return plan


def _render_overlay(task: Mapping[str, Any]) -> tuple[str, str | None]:
    from redres_analysis import plots
    from redres_analysis.analysis import series_from_bag
    from redres_bag.bagio import read_bag

    try:
        series = [series_from_bag(read_bag(bag), label=label) for bag, label in task["runs"]]
        fn = plots.fig_overlay_error if task["kind"] == "overlay_error" else \
            plots.fig_overlay_tau
        plots.save(fn(series), task["file"])
        return task["file"], None
    except Exception as err:  # noqa: BLE001
        return task["file"], f"{type(err).__name__}: {err}".splitlines()[0]


def render_overlays(rows: Sequence[Mapping[str, Any]], out_dir: Path, *, jobs: int
                    ) -> tuple[dict[str, str], list[str]]:
    """Draw the overlay figures from the bags; ``(stem -> file name, errors)``."""
    t = Table(rows)
    tasks = []
    for group in figure_groups():
        for stem, kind, members in group.overlays:
            runs = []
            for key, label in members:
                r = t.find(*key)
                if r is not None:
                    runs.append((str(out_dir / r["bag"]), label))
            if len(runs) >= 2:
                tasks.append({"file": str(out_dir / "figures" / f"{stem}.png"),
                              "kind": kind, "runs": runs, "stem": stem})
    made, errors = {}, []
    if jobs > 1 and len(tasks) > 1:
        with ProcessPoolExecutor(max_workers=min(jobs, len(tasks))) as pool:
            results = list(pool.map(_render_overlay, tasks))
    else:
        results = [_render_overlay(task) for task in tasks]
    for task, (file, err) in zip(tasks, results):
        if err is None:
            made[task["stem"]] = Path(file).name
        else:
            errors.append(f"{Path(file).name}: {err}")
    return made, errors


# ======================================================================================
# report
# ======================================================================================


def _fmt(x: Any) -> str:
    """Numbers for the report: 4 significant digits, scientific when large or small."""
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, (int, np.integer)):
        return str(int(x))
    if isinstance(x, (float, np.floating)):
        x = float(x)
        if math.isnan(x):
            return "—"
        if math.isinf(x):
            return "∞" if x > 0 else "−∞"
        if x == 0:
            return "0"
        a = abs(x)
        if a >= 1e5 or a < 1e-3:
            m, e = f"{x:.3e}".split("e")
            return f"{m}e{int(e)}"
        if a >= 1e3:
            return f"{x:.0f}"
        return f"{x:.4g}"
    return str(x)


def _jsonable(x: Any) -> Any:
    if isinstance(x, (np.floating,)):
        x = float(x)
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (np.bool_,)):
        return bool(x)
    if isinstance(x, float) and not math.isfinite(x):
        return None if math.isnan(x) else ("inf" if x > 0 else "-inf")
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    return x


#: metric table columns of the report: (key, header).
TABLE_COLUMNS: tuple[tuple[str, str], ...] = (
    ("scenario", "path"), ("gravity", "gravity"), ("damping", "damping"), ("k", "k"),
    ("pinv", "J#"), ("max_abs_tau", "max|τ| [N·m]"), ("rms_tau", "rms‖τ‖ [N·m]"),
    ("max_task_error", "max err [m]"), ("max_abs_qdot", "max|q̇| [rad/s]"),
    ("tau_reversals", "τ rev."), ("q_reversals", "q rev."),
    ("late_speed_max", "late ‖q̇‖ [rad/s]"), ("max_cond", "max cond"),
    ("pinv_disagreement", "lit/rob diff"), ("exact_error", "err vs exact"),
    ("t_end", "t_end [s]"), ("diverged", "diverged"),
)

CSV_COLUMNS: tuple[str, ...] = (
    "id", "scenario", "variant", "path", "gravity", "damping", "k", "pinv", "duration",
    "max_abs_tau", "rms_tau", "tau_min", "tau_max", "peak_to_rms", "effort",
    "max_task_error", "final_task_error", "max_abs_qdot", "peak_speed", "late_speed_max",
    "late_speed_rms", "late_null_speed_rms", "null_space_speed_max", "null_space_speed_rms",
    "tau_reversals", "q_reversals", "max_cond", "min_cond", "cond0", "pinv_disagreement",
    "exact_error", "exact_error_finite", "diverged", "diverged_reason", "t_end", "steps", "sim_s", "run_s", "source", "bag",
    "error",
)


def _cell(key: str, value: Any) -> str:
    if key in ("gravity", "damping"):
        return "on" if value else "off"
    if key == "diverged":
        return "yes" if value else ""
    return _fmt(value)


class Doc:
    """A tiny document model rendered to Markdown and to self-contained HTML."""

    def __init__(self) -> None:
        self.blocks: list[tuple[Any, ...]] = []

    def h(self, level: int, text: str, anchor: str | None = None) -> None:
        self.blocks.append(("h", level, text, anchor))

    def p(self, text: str) -> None:
        self.blocks.append(("p", text))

    def ul(self, items: Sequence[str]) -> None:
        self.blocks.append(("ul", list(items)))

    def table(self, headers: Sequence[str], rows: Sequence[Sequence[str]],
              classes: Sequence[str] | None = None) -> None:
        self.blocks.append(("table", list(headers), [list(r) for r in rows],
                            list(classes) if classes else None))

    def img(self, rel: str, caption: str) -> None:
        self.blocks.append(("img", rel, caption))

    def raw_md(self) -> str:
        out: list[str] = []
        for b in self.blocks:
            kind = b[0]
            if kind == "h":
                out.append("#" * b[1] + " " + b[2] + "\n")
            elif kind == "p":
                out.append(b[1] + "\n")
            elif kind == "ul":
                out.append("\n".join(f"- {it}" for it in b[1]) + "\n")
            elif kind == "table":
                headers, rows = b[1], b[2]
                esc = [[c.replace("|", "\\|") for c in r] for r in [headers, *rows]]
                out.append("| " + " | ".join(esc[0]) + " |")
                out.append("|" + "|".join("---" for _ in headers) + "|")
                out += ["| " + " | ".join(r) + " |" for r in esc[1:]]
                out.append("")
            elif kind == "img":
                out.append(f"![{b[2]}]({b[1]})\n\n*{b[2]}*\n")
        return "\n".join(out)

    def html(self, title: str, figure_dir: Path) -> str:
        def inline(text: str) -> str:
            s = html.escape(text)
            s = re.sub(r"\*\*(.+?)\*\*", r"<strong>\1</strong>", s)
            s = re.sub(r"`(.+?)`", r"<code>\1</code>", s)
            s = re.sub(r"(?<![\w*])\*(?!\s)(.+?)(?<!\s)\*(?![\w*])", r"<em>\1</em>", s)
            return s

        parts = [f"<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
                 f"<title>{html.escape(title)}</title><style>{_CSS}</style></head><body>"]
        for b in self.blocks:
            kind = b[0]
            if kind == "h":
                anchor = f' id="{html.escape(b[3])}"' if b[3] else ""
                parts.append(f"<h{b[1]}{anchor}>{inline(b[2])}</h{b[1]}>")
            elif kind == "p":
                parts.append(f"<p>{inline(b[1])}</p>")
            elif kind == "ul":
                parts.append("<ul>" + "".join(f"<li>{inline(i)}</li>" for i in b[1])
                             + "</ul>")
            elif kind == "table":
                headers, rows, classes = b[1], b[2], b[3]
                head = "".join(f"<th>{inline(c)}</th>" for c in headers)
                body = []
                for i, r in enumerate(rows):
                    cls = f' class="{classes[i]}"' if classes and classes[i] else ""
                    body.append(f"<tr{cls}>" + "".join(f"<td>{inline(c)}</td>" for c in r)
                                + "</tr>")
                parts.append(f"<div class=\"tw\"><table><thead><tr>{head}</tr></thead>"
                             f"<tbody>{''.join(body)}</tbody></table></div>")
            elif kind == "img":
                file = figure_dir.parent / b[1]
                try:
                    data = base64.b64encode(file.read_bytes()).decode("ascii")
                    src = f"data:image/png;base64,{data}"
                    parts.append(f"<figure><img alt=\"{html.escape(b[2])}\" src=\"{src}\">"
                                 f"<figcaption>{inline(b[2])}</figcaption></figure>")
                except OSError:
                    parts.append(f"<p class=\"missing\">(figure {html.escape(b[1])} "
                                 "missing)</p>")
        parts.append("</body></html>\n")
        return "\n".join(parts)


_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;max-width:1100px;
margin:2em auto;padding:0 1em;color:#222;line-height:1.45}
h1{border-bottom:2px solid #444}h2{border-bottom:1px solid #bbb;margin-top:2em}
table{border-collapse:collapse;font-size:.85em;margin:.5em 0}
th,td{border:1px solid #ccc;padding:.2em .45em;text-align:left;vertical-align:top}
th{background:#f0f0f0;position:sticky;top:0}.tw{overflow-x:auto}
tr.confirmed td:first-child{border-left:5px solid #2a8f3c}
tr.not-confirmed td:first-child{border-left:5px solid #c0392b}
tr.not-tested td:first-child{border-left:5px solid #999}
figure{margin:1em 0}figure img{max-width:100%;border:1px solid #ddd}
figcaption{font-size:.85em;color:#555}code{background:#f4f4f4;padding:0 .2em}
.missing{color:#a00}
"""


def _numbers_text(numbers: Sequence[tuple[str, Any, str]]) -> str:
    return "; ".join(f"{label} = {_fmt(value)}{(' ' + unit) if unit and unit != '×' else ''}"
                     f"{'×' if unit == '×' else ''}" for label, value, unit in numbers)


def _values_text(values: Sequence[Any]) -> str:
    return "{" + ", ".join(("on" if v else "off") if isinstance(v, bool) else _fmt(v)
                           for v in values) + "}"


def _grid_text(grid: Grid) -> str:
    axes = "; ".join(f"{n} ∈ {_values_text(vals)}" for n, vals in grid.axes.items())
    text = f"Axes: {axes}."
    if grid.set:
        text += " Set for every run: " + ", ".join(
            f"{k} = {_values_text([v])[1:-1]}" for k, v in grid.set.items()) + "."
    for var in grid.variants:
        sets = ", ".join(f"{k} = {_values_text([v])[1:-1]}" for k, v in var.set.items())
        where = ", ".join(f"{n} ∈ {_values_text(xs)}" for n, xs in var.axes.items())
        text += f" Variant `{var.name}`: {sets}" + (f" for {where}" if where else "") + "."
    return text


def build_report(grid: Grid, rows: Sequence[Mapping[str, Any]], verdicts: Sequence[Verdict],
                 scores: Sequence[KScore], advice: str, overlays: Mapping[str, str], *,
                 timings: Mapping[str, float], mode: str, errors: Sequence[str] = ()
                 ) -> Doc:
    """The report's document (rendered by :meth:`Doc.raw_md` and :meth:`Doc.html`)."""
    t = Table(rows)
    doc = Doc()
    doc.h(1, f"redres study: {grid.name}")
    ok_rows = [r for r in rows if not r.get("error")]
    n_conf = sum(v.status == CONFIRMED for v in verdicts)
    n_not = sum(v.status == NOT_CONFIRMED for v in verdicts)
    n_nt = sum(v.status == NOT_TESTED for v in verdicts)
    doc.p(f"{len(rows)} runs ({'through `redres launch`' if mode == 'ros' else 'headless'}) "
          f"of the grid `{grid.path.name}` on {', '.join(grid.scenarios)}; "
          f"{len(rows) - len(ok_rows)} failed. Claims: {n_conf} confirmed, {n_not} not "
          f"confirmed, {n_nt} not tested. Generated "
          f"{_dt.datetime.now().strftime('%Y-%m-%d %H:%M:%S')}.")
    if grid.description:
        doc.p(grid.description)
    doc.p(_grid_text(grid))
    doc.p("Definitions used by the verdicts: a run *follows the path* when it does not "
          f"diverge and its task error ‖r_d − f(q)‖ stays below {_fmt(TRACK_TOL)} m; "
          "*reversals* count the turning points of each joint's τ (or q) whose swing "
          f"exceeds {int(REVERSAL_FRACTION * 100)} % of that signal's 2–98 percentile range "
          f"(q: at least {REVERSAL_Q_MIN} rad), summed over the joints (an oscillation "
          f"count); *late* = the last {int(LATE_FRACTION * 100)} % of the run; *lit/rob diff* "
          "= max over the run's states of ‖τ_literal − τ_robust‖ / max(‖τ_robust‖, 1 N·m), "
          "both J# evaluations on the same state (∞: the literal one is not finite); *err "
          "vs exact* (runs whose cond exceeds 1/eps) = the same relative difference between "
          f"the run's torques and the law with J# in {EXACT_DPS}-digit arithmetic on "
          f"{EXACT_SAMPLES} sampled states and the last three. A run "
          "*diverges* when |τ| exceeds tau_bound or turns non-finite; it then stops.")
    if errors:
        doc.h(2, "Failures")
        doc.ul(errors)

    # --- claims
    doc.h(2, "Claims of the seed (sections 4–6) and verdicts", "claims")
    doc.table(["claim", "§", "verdict", "in short (numbers below)"],
              [[v.id, v.section, v.status, v.detail] for v in verdicts],
              classes=[v.status.replace(" ", "-") for v in verdicts])
    for v in verdicts:
        doc.h(3, f"{v.id} — {v.status}", f"claim-{v.id}")
        who = "Our explanation" if v.id.endswith("*") else "Seed"
        doc.p(f"**{who} (§{v.section}):** {v.claim}")
        doc.p(f"**Criterion:** {v.criterion}")
        if v.numbers:
            doc.p(f"**Measured:** {_numbers_text(v.numbers)}.")
        doc.p(f"**Verdict: {v.status}** — {v.detail}.")
    k20 = next((v for v in verdicts if v.id == "6-f*"), None)
    if k20 is not None and k20.status == CONFIRMED:
        num = {label: value for label, value, _ in k20.numbers}

        def pick(prefix: str) -> str:
            return next((_fmt(v) for k, v in num.items() if k.startswith(prefix)), "—")

        doc.p("**On k = 20.** The seed's k = 20 result belongs to floating point, not to "
              "the law. Evaluated as written, J# = M^18 Jᵀ (J M^18 Jᵀ)⁻¹ inverts a 2×2 "
              f"matrix whose condition number is at least {pick('smallest cond')} at the "
              f"start (1/eps = {pick('1/eps')}), so its inverse has no correct digit: the "
              "literal torques are off the law (evaluated in "
              f"{EXACT_DPS}-digit arithmetic on the same states) by at least "
              f"{pick('smallest error of a literal')} (relative) from the first steps, and every "
              f"literal run stops within {pick('latest stop')} s. The same law evaluated in "
              "the eigenbasis of M (scaled, graded SVD, never forming J M^18 Jᵀ) matches "
              f"the {EXACT_DPS}-digit law to {pick('largest error of a robust')} and, in "
              "the seed's setting (linear path, no gravity), follows the path with a task "
              f"error of {pick('robust k=20 (linear, no gravity): max task')} m and torques "
              "like those of k = 2 (6-f).")
        lost = [r for r in t.rows if r["pinv"] == "robust" and float(r["k"]) == 20.0
                and not followed(r)]
        if lost:
            exact = [r for r in lost if exactness(r) == "exact"]
            text = ("Robust k = 20 runs that do lose the path: "
                    + ", ".join(r["id"] for r in lost) + ". ")
            if len(exact) == len(lost):
                text += ("Their torques are the law's on every checked state (within "
                         f"{_fmt(max(float(r['exact_error']) for r in exact))} of the "
                         f"{EXACT_DPS}-digit evaluation): those failures are the law's own, "
                         "not floating point's.")
            else:
                text += ("Not all of them were confirmed against the high-precision law: "
                         + "; ".join(f"{r['id']}: {_cause_text(r)}" for r in lost) + ".")
            doc.p(text)

    # --- which k
    doc.h(2, "Which k to use and why", "which-k")
    doc.p(advice)
    if scores:
        doc.table(["k", "failures", "mean rank", "cells first", "max|τ| / best (geo.)",
                   "max|τ| / best (max)", "worst max|τ| [N·m]", "worst err [m]",
                   "worst max|q̇| [rad/s]"],
                  [[_fmt(s.k), f"{s.failures}/{s.cells}", _fmt(s.mean_rank), str(s.firsts),
                    _fmt(s.geo_peak_ratio), _fmt(s.max_peak_ratio), _fmt(s.worst_peak),
                    _fmt(s.worst_error), _fmt(s.worst_qdot)] for s in scores])
        doc.p("Cells: every (path, gravity, damping) combination where the task needs "
              "torque (the hold task without gravity needs none for any k). Per cell the "
              "k are ranked by max|τ|, runs that lose the path last; robust J# throughout.")

    # --- figures
    doc.h(2, "The seed's figures, re-made", "figures")
    for group in figure_groups():
        doc.h(3, f"{group.title} ({group.seed})")
        doc.p(group.text)
        any_fig = False
        for key, kinds in group.single:
            r = t.find(*key)
            if r is None:
                doc.p(f"(run {run_key(*key)} not in the grid)")
                continue
            for kind in kinds:
                name = (r.get("figures") or {}).get(kind)
                if name:
                    any_fig = True
                    doc.img(f"figures/{name}",
                            f"{_FIG_WORD[kind]} — {r['id']} (max|τ| {_fmt(r['max_abs_tau'])} "
                            f"N·m, max error {_fmt(r['max_task_error'])} m"
                            f"{', diverged at ' + _fmt(r['t_end']) + ' s' if r['diverged'] else ''})")
        for stem, kind, _ in group.overlays:
            if stem in overlays:
                any_fig = True
                doc.img(f"figures/{overlays[stem]}",
                        f"{'Task errors' if kind == 'overlay_error' else 'Torques'} overlaid "
                        f"— {stem}")
        if not any_fig:
            doc.p("(no figure: the grid lacks these runs)")

    # --- metrics table
    doc.h(2, "Metrics of the grid", "metrics")
    doc.p("One row per run (also in `metrics.csv` and `metrics.json`, with more columns).")
    doc.table([h for _, h in TABLE_COLUMNS] + ["run"],
              [[_cell(key, r.get(key, "")) for key, _ in TABLE_COLUMNS] +
               [f"[{r['id']}]({r['bag']})" if r.get("bag") else r["id"]]
               for r in ok_rows])
    doc.h(2, "Timing")
    doc.p(", ".join(f"{k}: {_fmt(v)} s" for k, v in timings.items()) + ".")
    return doc


_FIG_WORD = {"tau": "τ(t)", "joints": "q(t), q̇(t)", "error": "task error", "cond": "cond(t)",
             "path": "end-effector path"}


def write_outputs(out_dir: Path, grid: Grid, rows: Sequence[Mapping[str, Any]],
                  verdicts: Sequence[Verdict], scores: Sequence[KScore], advice: str,
                  overlays: Mapping[str, str], *, timings: Mapping[str, float], mode: str,
                  errors: Sequence[str] = ()) -> dict[str, Path]:
    """Write metrics.csv/json, claims.json, report.md and report.html into ``out_dir``."""
    paths = {name: out_dir / name for name in ("metrics.csv", "metrics.json", "claims.json",
                                               "report.md", "report.html")}
    with open(paths["metrics.csv"], "w", newline="", encoding="utf-8") as fh:
        writer = csv.writer(fh)
        extra = sorted({k for r in rows for k in r} - set(CSV_COLUMNS) - {"figures"})
        writer.writerow(list(CSV_COLUMNS) + extra)
        for r in rows:
            writer.writerow([_csv(r.get(c, "")) for c in list(CSV_COLUMNS) + extra])
    meta = {"grid": str(grid.path), "name": grid.name, "mode": mode,
            "axes": grid.axes, "set": grid.set,
            "variants": [{"name": v.name, "axes": v.axes, "set": v.set} for v in grid.variants],
            "timings": dict(timings)}
    paths["metrics.json"].write_text(json.dumps(_jsonable({**meta, "runs": list(rows)}),
                                                indent=1) + "\n", encoding="utf-8")
    paths["claims.json"].write_text(json.dumps(_jsonable({
        "claims": [v.as_dict() for v in verdicts],
        "which_k": {"advice": advice, "scores": [s.__dict__ for s in scores]}}),
        indent=1) + "\n", encoding="utf-8")
    doc = build_report(grid, rows, verdicts, scores, advice, overlays, timings=timings,
                       mode=mode, errors=errors)
    paths["report.md"].write_text(doc.raw_md(), encoding="utf-8")
    paths["report.html"].write_text(doc.html(f"redres study: {grid.name}",
                                             out_dir / "figures"), encoding="utf-8")
    return paths


def _csv(value: Any) -> Any:
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else ("nan" if math.isnan(value) else
                                                         ("inf" if value > 0 else "-inf"))
    return value


# ======================================================================================
# the whole study
# ======================================================================================


@dataclass
class StudyResult:
    """What :func:`run_study` made."""

    out: Path
    rows: list[dict[str, Any]]
    verdicts: list[Verdict]
    scores: list[KScore]
    advice: str
    timings: dict[str, float]
    paths: dict[str, Path]
    errors: list[str]

    @property
    def failed(self) -> list[dict[str, Any]]:
        """Rows of runs that could not be done."""
        return [r for r in self.rows if r.get("error")]


def default_out_dir(now: _dt.datetime | None = None) -> Path:
    """``studies/<YYYYmmdd-HHMMSS>`` (numbered if it exists)."""
    stamp = (now or _dt.datetime.now()).strftime("%Y%m%d-%H%M%S")
    base = Path("studies") / stamp
    path, n = base, 1
    while path.exists():
        n += 1
        path = base.with_name(f"{stamp}_{n}")
    return path


def prepare_out_dir(out: Path) -> None:
    """Create ``out`` with ``bags/`` and ``figures/``; an existing non-empty folder is an
    error (bags are never overwritten)."""
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise RedresError(f"output folder '{out}' exists and is not empty; refusing "
                               "to overwrite a study")
    try:
        (out / "bags").mkdir(parents=True, exist_ok=True)
        (out / "figures").mkdir(exist_ok=True)
    except OSError as err:
        raise RedresError(f"cannot create output folder '{out}': {err.strerror}") \
            from err


def run_study(grid_path: str | Path, out: str | Path | None = None, *, jobs: int | None = None,
              ros: bool = False, extra_set: Mapping[str, Any] | None = None,
              progress: bool = True, stream: TextIO | None = None) -> StudyResult:
    """Load, expand and validate the grid, run it, judge the claims, write the report."""
    t0 = time.perf_counter()
    grid = load_grid(grid_path, extra_set=extra_set)
    specs = expand(grid)
    params = validate_specs(grid, specs)
    out_dir = Path(out) if out is not None else default_out_dir()
    prepare_out_dir(out_dir)
    out_dir = out_dir.resolve()
    jobs = max(1, int(jobs or os.cpu_count() or 1))
    plan = single_figure_plan(specs, params)
    # long runs first (by simulated length), short ones fill the gaps at the end
    order = sorted(range(len(specs)), key=lambda i: (
        -(float(params[i]["duration"]) + float(params[i]["settle"])) / float(params[i]["dt"]),
        i))
    tasks = [{"spec": specs[i], "out": str(out_dir), "figures": plan.get(specs[i].id, [])}
             for i in order]
    bar = Progress(len(tasks), "runs", stream=stream, enabled=progress)
    t1 = time.perf_counter()
    done = run_grid(tasks, jobs=jobs, ros=ros, progress=bar)
    by_id = {r["id"]: r for r in done}
    rows = [by_id[s.id] for s in specs]
    t2 = time.perf_counter()
    overlays, fig_errors = render_overlays(rows, out_dir, jobs=jobs)
    t3 = time.perf_counter()
    verdicts = evaluate_claims(rows)
    scores, advice = recommend_k(rows)
    errors = [f"{r['id']}: {r['error']}" for r in rows if r.get("error")] + fig_errors
    timings = {"validate": t1 - t0, "runs": t2 - t1, "overlays": t3 - t2}
    paths = write_outputs(out_dir, grid, rows, verdicts, scores, advice, overlays,
                          timings=timings, mode="ros" if ros else "headless", errors=errors)
    timings["report"] = time.perf_counter() - t3
    timings["total"] = time.perf_counter() - t0
    # the report's timing line was written before "report"/"total" were known: rewrite
    paths = write_outputs(out_dir, grid, rows, verdicts, scores, advice, overlays,
                          timings=timings, mode="ros" if ros else "headless", errors=errors)
    return StudyResult(out_dir, rows, verdicts, scores, advice, timings, paths, errors)


def summary_lines(result: StudyResult) -> list[str]:
    """Console summary: one line per claim, the advice, the files."""
    lines = [f"redres study: {len(result.rows)} runs, {len(result.failed)} failed, "
             f"{result.timings.get('total', 0):.1f} s -> {result.out}"]
    for v in result.verdicts:
        lines.append(f"  {v.id:<11} {v.status:<14} {v.detail}")
    lines.append("  which k: " + result.advice)
    for name in ("report.html", "report.md", "metrics.csv"):
        if name in result.paths:
            lines.append(f"  {name}: {result.paths[name]}")
    return lines


def parse_set(texts: Sequence[str]) -> dict[str, Any]:
    """``name:=value`` texts into a dict (values read as YAML, checked by the schema)."""
    from redres_core.errors import ConfigError
    from redres_core.params import parse_override

    out: dict[str, Any] = {}
    for text in texts:
        try:
            name, value = parse_override(text)
        except ConfigError as err:
            raise RedresError(f"--set {text}: {err}") from err
        out[name] = value
    return out


__all__ = [
    "CLAIMS", "CONFIRMED", "NOT_CONFIRMED", "NOT_TESTED", "STATUSES", "Claim", "Doc",
    "Grid", "GridError", "KScore", "MissingRuns", "Progress", "RunSpec", "StudyResult",
    "Table", "Variant", "Verdict", "count_reversals", "default_grid_path",
    "evaluate_claims", "expand", "figure_groups", "literal_disagreement", "load_grid",
    "recommend_k", "reversals", "run_grid", "run_headless_task", "run_metrics",
    "run_ros_task", "run_study", "summary_lines", "validate_specs", "write_outputs",
]
