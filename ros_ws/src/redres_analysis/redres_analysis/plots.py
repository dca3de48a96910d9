"""Figures of runs (matplotlib ``Figure`` objects, no pyplot state, so no backend is
selected or needed; saving renders with Agg): each function returns a Figure.

Every figure has a title naming the run and its main settings, axis labels with units, a
legend per joint (or per run), and the run's runtime parameter changes as vertical dashed
lines annotated with the new value (``k = 1``). Save with :func:`save` (PNG, modest dpi).
"""

from __future__ import annotations

import math
import textwrap
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from redres_analysis.series import RunSeries

__all__ = [
    "DPI",
    "arm_points",
    "fig_cond",
    "fig_joints",
    "fig_overlay_error",
    "fig_overlay_tau",
    "fig_path",
    "fig_tau",
    "fig_task_error",
    "format_value",
    "param_evolution",
    "run_title",
    "save",
]

DPI = 110
_WIDE = (9.0, 4.8)
_JOINT_COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple",
                 "tab:brown", "tab:pink")
_LW = 1.2


# --------------------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------------------


def format_value(value: Any) -> str:
    """Short text of a parameter value: ``1``, ``0.5``, ``on``/``off``, ``[400, 400]``."""
    if isinstance(value, bool):
        return "on" if value else "off"
    if isinstance(value, float):
        return f"{value:g}"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(format_value(x) for x in value) + "]"
    return str(value)


def param_evolution(s: RunSeries, name: str) -> str:
    """``2`` or ``2 → 1 → 0``: a parameter's initial value and its runtime changes."""
    def text(value: Any) -> str:
        return format_value(float(value) if name == "k" else value)

    values = [text(s.params.get(name))]
    for _, _, cname, value in s.changes:
        if cname == name and text(value) != values[-1]:
            values.append(text(value))
    return " → ".join(values)


def run_title(s: RunSeries) -> str:
    """``label (scenario)`` over ``k = 2 → 1, gravity on, damping on, pinv robust`` (and the
    outcome when it is not ``ok``: ``INTERRUPTED (stopped by a signal after ...)``)."""
    p = s.params
    bits = [f"k = {param_evolution(s, 'k')}"]
    for name in ("gravity", "damping"):
        if name in p:
            bits.append(f"{name} {param_evolution(s, name)}")
    if "pinv" in p:
        bits.append(f"pinv {param_evolution(s, 'pinv')}")
    head = s.label if s.scenario in ("", s.label) else f"{s.label} ({s.scenario})"
    tail = ", ".join(bits)
    verdict = s.verdict
    if not verdict.ok:
        tail += "\n" + textwrap.fill(verdict.headline, width=110)
    return f"{head}\n{tail}"


def _new_figure(figsize: tuple[float, float] = _WIDE, nrows: int = 1,
                sharex: bool = True) -> tuple[Figure, list[Axes]]:
    fig = Figure(figsize=figsize, layout="constrained")
    axes = fig.subplots(nrows, 1, sharex=sharex, squeeze=False)[:, 0]
    return fig, list(axes)


def _joint_label(s: RunSeries, j: int, symbol: str) -> str:
    name = s.joint_names[j] if j < len(s.joint_names) else f"joint{j + 1}"
    return f"{symbol}$_{{{j + 1}}}$ ({name})"


def _change_groups(s: RunSeries) -> list[tuple[float, str]]:
    """Changes grouped by time: ``[(t, "k = 1, damping = off"), ...]``."""
    groups: dict[float, list[str]] = {}
    for t, _, name, value in s.changes:
        groups.setdefault(round(float(t), 9), []).append(f"{name} = {format_value(value)}")
    return sorted((t, ", ".join(dict.fromkeys(texts))) for t, texts in groups.items())


def _draw_changes(ax: Axes, s: RunSeries, *, annotate: bool = True,
                  color: str = "0.35") -> None:
    """Vertical dashed lines at the run's parameter changes, annotated with the new value."""
    trans = ax.get_xaxis_transform()
    for t, text in _change_groups(s):
        ax.axvline(t, color=color, linestyle="--", linewidth=1.0, zorder=1)
        if annotate:
            ax.text(t, 0.98, f" {text}", transform=trans, rotation=0, ha="left",
                    va="top", fontsize=8.5, color=color,
                    bbox={"boxstyle": "round,pad=0.2", "fc": "white", "ec": "none",
                          "alpha": 0.8}, zorder=5)


def _finite_positive(y: np.ndarray) -> np.ndarray:
    out = np.asarray(y, dtype=float).copy()
    out[~np.isfinite(out) | (out <= 0.0)] = np.nan
    return out


def _robust_limits(ax: Axes, values: np.ndarray, *, pad: float = 0.08) -> None:
    """Linear y-limits over the finite values (ignoring NaN/inf), padded."""
    finite = values[np.isfinite(values)]
    if not finite.size:
        return
    lo, hi = float(finite.min()), float(finite.max())
    span = hi - lo if hi > lo else max(abs(hi), 1.0)
    ax.set_ylim(lo - pad * span, hi + pad * span)


def _xlim(ax: Axes, series: Sequence[RunSeries]) -> None:
    ends = [float(s.t[-1]) for s in series if len(s)]
    starts = [float(s.t[0]) for s in series if len(s)]
    if ends and max(ends) > min(starts):
        ax.set_xlim(min(starts), max(ends))


def _nice(x: float) -> float:
    """The 1-2-5 number at or above ``x`` (> 0)."""
    exp = math.floor(math.log10(x))
    for m in (1.0, 2.0, 5.0, 10.0):
        if m * 10.0**exp >= x:
            return m * 10.0**exp
    return 10.0 ** (exp + 1)


def _spiky_symlog(ax: Axes, values: np.ndarray, *, ratio: float = 10.0) -> float | None:
    """Switch ``ax`` to a symlog y scale if a few spikes dwarf the rest of ``values``.

    "Spiky": the peak |value| is above ``ratio`` times the 95th percentile. The linear
    range is then ±(95th percentile, rounded up to 1-2-5), so the ordinary motion stays
    readable and the spikes stay on scale. Returns the linear threshold, or None.
    """
    a = np.abs(values[np.isfinite(values)])
    if a.size < 20:
        return None
    peak, typical = float(a.max()), float(np.percentile(a, 95))
    if not (typical > 0.0 and peak > ratio * typical):
        return None
    from matplotlib.ticker import FuncFormatter, NullFormatter, SymmetricalLogLocator

    lin = _nice(typical)
    ax.set_yscale("symlog", linthresh=lin, linscale=1.0)
    ax.yaxis.set_major_locator(SymmetricalLogLocator(linthresh=lin, base=10.0,
                                                     subs=[1.0, 2.0, 5.0]))
    ax.yaxis.set_major_formatter(FuncFormatter(lambda y, _: f"{y:g}"))
    ax.yaxis.set_minor_formatter(NullFormatter())
    lo, hi = float(values[np.isfinite(values)].min()), float(values[np.isfinite(values)].max())
    ax.set_ylim(lo * 1.3 if lo < -lin else lo - 0.15 * lin,
                hi * 1.3 if hi > lin else hi + 0.15 * lin)
    return lin


def _log_labels(ax: Axes, values: np.ndarray) -> None:
    """Readable tick labels on a log y axis whatever its span.

    Under one decade, matplotlib would label one or two ticks: use 4-7 plain-number
    ticks instead; under ~2 decades label the minor ticks too; else the defaults.
    """
    from matplotlib.ticker import (
        FixedLocator,
        FuncFormatter,
        LogFormatterSciNotation,
        MaxNLocator,
        NullFormatter,
        NullLocator,
    )

    y = values[np.isfinite(values) & (values > 0)]
    if not y.size:
        return
    lo, hi = float(y.min()), float(y.max())
    numdec = math.log10(hi / lo) if hi > lo else 0.0
    if numdec < 1.0:
        ticks = [t for t in MaxNLocator(6).tick_values(lo, hi) if t > 0]
        ax.yaxis.set_major_locator(FixedLocator(ticks))
        ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:.3g}"))
        ax.yaxis.set_minor_locator(NullLocator())
        ax.yaxis.set_minor_formatter(NullFormatter())
        pad = (hi / lo) ** 0.05 if hi > lo else 1.2
        ax.set_ylim(lo / pad, hi * pad)
    elif numdec < 3.0:
        ax.yaxis.set_minor_formatter(LogFormatterSciNotation(labelOnlyBase=False,
                                                             minor_thresholds=(3.0, 1.0)))
        ax.tick_params(axis="y", which="minor", labelsize=7.5)


def _legend(ax: Axes, **kw: Any) -> None:
    handles, _ = ax.get_legend_handles_labels()
    if handles:
        kw.setdefault("fontsize", 8.5)
        kw.setdefault("loc", "best")
        ax.legend(**kw)


# --------------------------------------------------------------------------------------
# single-run figures
# --------------------------------------------------------------------------------------


def fig_tau(s: RunSeries) -> Figure:
    """Commanded joint torques τ(t) [N m], one line per joint."""
    fig, (ax,) = _new_figure()
    for j in range(s.n_joints):
        ax.plot(s.t, s.tau[:, j], color=_JOINT_COLORS[j % len(_JOINT_COLORS)], lw=_LW,
                label=_joint_label(s, j, "τ"))
    ax.axhline(0.0, color="0.8", lw=0.8, zorder=0)
    _robust_limits(ax, s.tau)
    lin = _spiky_symlog(ax, s.tau)
    _draw_changes(ax, s)
    _xlim(ax, [s])
    ax.set_xlabel("time t [s]")
    ax.set_ylabel("commanded torque τ [N·m]" if lin is None else
                  f"commanded torque τ [N·m]\n(symlog, linear within ±{lin:g})")
    ax.set_title(f"Joint torques — {run_title(s)}", fontsize=10.5)
    ax.grid(True, alpha=0.3)
    _legend(ax)
    return fig


def fig_joints(s: RunSeries) -> Figure:
    """Joint positions q(t) [rad] and velocities q̇(t) [rad/s] in two panels."""
    fig, (ax_q, ax_v) = _new_figure((9.0, 6.4), nrows=2)
    for j in range(s.n_joints):
        color = _JOINT_COLORS[j % len(_JOINT_COLORS)]
        ax_q.plot(s.t, s.q[:, j], color=color, lw=_LW, label=_joint_label(s, j, "q"))
        ax_v.plot(s.t, s.v[:, j], color=color, lw=_LW, label=_joint_label(s, j, "q̇"))
    ax_v.axhline(0.0, color="0.8", lw=0.8, zorder=0)
    _robust_limits(ax_q, s.q)
    _robust_limits(ax_v, s.v)
    for ax in (ax_q, ax_v):
        _draw_changes(ax, s, annotate=ax is ax_q)
        ax.grid(True, alpha=0.3)
        _legend(ax)
    _xlim(ax_v, [s])
    ax_q.set_ylabel("joint position q [rad]")
    ax_v.set_ylabel("joint velocity q̇ [rad/s]")
    ax_v.set_xlabel("time t [s]")
    ax_q.set_title(f"Joint motion — {run_title(s)}", fontsize=10.5)
    return fig


def fig_task_error(s: RunSeries) -> Figure:
    """Task error ||r_d − f(q)|| [m] on a log scale."""
    fig, (ax,) = _new_figure()
    err = _finite_positive(s.task_error)
    ax.semilogy(s.t, err, color="tab:red", lw=_LW, label="‖r$_d$ − f(q)‖")
    _draw_changes(ax, s)
    _xlim(ax, [s])
    ax.set_xlabel("time t [s]")
    ax.set_ylabel("task error ‖r$_d$ − f(q)‖ [m]")
    _log_labels(ax, err)
    ax.set_title(f"Task error — {run_title(s)}", fontsize=10.5)
    ax.grid(True, which="both", alpha=0.3)
    _legend(ax)
    return fig


def fig_cond(s: RunSeries) -> Figure:
    """Condition number of J M^(k−2) J^T [-] on a log scale."""
    fig, (ax,) = _new_figure()
    cond = _finite_positive(s.cond)
    ax.semilogy(s.t, cond, color="tab:purple", lw=_LW,
                label="κ(J M$^{k-2}$ J$^T$)")
    _draw_changes(ax, s)
    _xlim(ax, [s])
    ax.set_xlabel("time t [s]")
    ax.set_ylabel("condition number κ [-]")
    _log_labels(ax, cond)
    ax.set_title(f"Conditioning of the weighted task inertia — {run_title(s)}",
                 fontsize=10.5)
    ax.grid(True, which="both", alpha=0.3)
    _legend(ax)
    return fig


def arm_points(s: RunSeries, q: np.ndarray) -> np.ndarray:
    """Points of the arm drawing at configuration ``q``: base, every joint origin and the
    task frame, (n + 2, 2) [m] in the x-y plane, from Pinocchio's ``oMi`` / ``oMf``."""
    import pinocchio as pin

    robot = s.robot
    model, data = robot.model, robot.data
    pin.forwardKinematics(model, data, np.asarray(q, dtype=float))
    pin.updateFramePlacement(model, data, robot.frame_id)
    pts = [data.oMi[i].translation[:2].copy() for i in range(model.njoints)]
    pts.append(data.oMf[robot.frame_id].translation[:2].copy())
    return np.array(pts)


def fig_path(s: RunSeries, poses: int = 5) -> Figure:
    """Desired vs actual end-effector path in the x-y plane [m], equal aspect, start and
    end marked, ``poses`` arm configurations drawn faintly (0: none)."""
    fig, (ax,) = _new_figure((7.0, 6.4))
    ok = np.isfinite(s.q).all(axis=1)
    idx = np.flatnonzero(ok)
    if poses and idx.size:
        picks = np.unique(np.linspace(idx[0], idx[-1], max(poses, 2)).round().astype(int))
        tips = s.r[np.isfinite(s.r).all(axis=1)]
        center = float(np.mean([tips[:, 0].min(), tips[:, 0].max()])) if tips.size else 0.0
        span = float(np.ptp(tips, axis=0).max()) if tips.size else 1.0
        labels: list[tuple[np.ndarray, list[str]]] = []
        for n, i in enumerate(picks):
            if not ok[i]:
                continue
            pts = arm_points(s, s.q[i])
            alpha = 0.15 + 0.35 * n / max(len(picks) - 1, 1)
            ax.plot(pts[:, 0], pts[:, 1], "-", color="0.3", lw=2.0, alpha=alpha,
                    solid_capstyle="round", zorder=1,
                    label="arm (faint: earlier)" if n == len(picks) - 1 else None)
            ax.plot(pts[1:-1, 0], pts[1:-1, 1], "o", color="0.3", ms=3.5, alpha=alpha,
                    zorder=1)
            near = [lab for lab in labels
                    if np.linalg.norm(lab[0] - pts[-1]) < 0.03 * span]
            if near:
                near[0][1].append(f"{s.t[i]:.2f} s")
            else:
                labels.append((pts[-1], [f"{s.t[i]:.2f} s"]))
        for tip_xy, texts in labels:
            right = tip_xy[0] > center
            ax.annotate(", ".join(texts), (float(tip_xy[0]), float(tip_xy[1])),
                        textcoords="offset points",
                        xytext=(-9, -4) if right else (9, -4), ha="right" if right else "left",
                        va="top", fontsize=7.5, color="0.3", zorder=5)
        ax.plot([0.0], [0.0], marker="s", color="k", ms=7, zorder=3, label="base")
    ax.plot(s.rd[:, 0], s.rd[:, 1], "-", color="tab:blue", lw=4.0, alpha=0.35,
            solid_capstyle="round", label="desired r$_d$", zorder=2)
    err = s.task_error[np.isfinite(s.task_error)]
    err_text = f" (max error {err.max():.2g} m)" if err.size else ""
    ax.plot(s.r[:, 0], s.r[:, 1], "-", color="tab:red", lw=1.2,
            label=f"actual f(q){err_text}", zorder=3)
    fin = np.flatnonzero(np.isfinite(s.r).all(axis=1))
    if fin.size:
        a, b = s.r[fin[0]], s.r[fin[-1]]
        ax.plot(*a, "o", color="tab:green", ms=12, zorder=4,
                label=f"start (t = {s.t[fin[0]]:.2f} s)")
        ax.plot(*b, "X", color="k", ms=8, zorder=4,
                label=f"end (t = {s.t[fin[-1]]:.2f} s)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"End-effector path — {run_title(s)}", fontsize=10.5)
    ax.grid(True, alpha=0.3)
    _legend(ax, loc="best")
    return fig


# --------------------------------------------------------------------------------------
# overlays
# --------------------------------------------------------------------------------------


def _run_colors(n: int) -> list[Any]:
    from matplotlib import colormaps

    if n <= 10:
        cmap = colormaps["tab10"]
        return [cmap(i) for i in range(n)]
    cmap = colormaps["viridis"]
    return [cmap(i / max(n - 1, 1)) for i in range(n)]


def _overlay_widths(n: int) -> list[float]:
    """Line widths of n overlaid runs, thickest first, so identical runs stay visible."""
    if n <= 1:
        return [_LW]
    return [2.8 - 1.9 * i / (n - 1) for i in range(n)]


def _draw_overlay_changes(ax: Axes, series: Sequence[RunSeries], colors: Sequence[Any],
                          *, annotate: bool) -> None:
    trans = ax.get_xaxis_transform()
    row = 0
    for s, color in zip(series, colors, strict=True):
        for t, text in _change_groups(s):
            ax.axvline(t, color=color, linestyle="--", lw=0.9)
            if annotate:
                ax.text(t, 0.97 - 0.09 * (row % 4), f" {s.label}: {text}", transform=trans,
                        ha="left", va="top", fontsize=7.5, color=color,
                        bbox={"boxstyle": "round,pad=0.15", "fc": "white", "ec": "none",
                              "alpha": 0.8}, zorder=5)
                row += 1


def fig_overlay_tau(series: Sequence[RunSeries]) -> Figure:
    """τ_j(t) [N m] of several runs: one subplot per joint, one line per run."""
    n = max((s.n_joints for s in series), default=0) or 1
    fig, axes = _new_figure((9.0, 2.3 + 2.0 * n), nrows=n)
    colors = _run_colors(len(series))
    widths = _overlay_widths(len(series))
    for j, ax in enumerate(axes):
        for s, color, lw in zip(series, colors, widths, strict=True):
            if j < s.n_joints:
                ax.plot(s.t, s.tau[:, j], color=color, lw=lw, label=s.label)
        _draw_overlay_changes(ax, series, colors, annotate=j == 0)
        ax.axhline(0.0, color="0.8", lw=0.8, zorder=0)
        col = (np.concatenate([s.tau[:, j] for s in series if j < s.n_joints])
               if series else np.zeros(0))
        _robust_limits(ax, col)
        lin = _spiky_symlog(ax, col)
        ax.set_ylabel(f"τ$_{{{j + 1}}}$ [N·m]" if lin is None else
                      f"τ$_{{{j + 1}}}$ [N·m]\n(symlog ±{lin:g})")
        ax.grid(True, alpha=0.3)
    _xlim(axes[-1], series)
    axes[-1].set_xlabel("time t [s]")
    axes[0].set_title("Commanded joint torques, per joint (dashed: parameter changes)",
                      fontsize=10.5)
    handles, labels = axes[0].get_legend_handles_labels()
    if handles:
        fig.legend(handles, labels, loc="outside lower center",
                   ncol=min(len(labels), 4), fontsize=8.5)
    return fig


def fig_overlay_error(series: Sequence[RunSeries]) -> Figure:
    """Task error [m] of several runs on a log scale."""
    fig, (ax,) = _new_figure()
    errs = []
    colors = _run_colors(len(series))
    for s, color, lw in zip(series, colors, _overlay_widths(len(series)), strict=True):
        errs.append(_finite_positive(s.task_error))
        ax.semilogy(s.t, errs[-1], color=color, lw=lw, label=s.label)
    _draw_overlay_changes(ax, series, colors, annotate=True)
    _xlim(ax, series)
    ax.set_xlabel("time t [s]")
    ax.set_ylabel("task error ‖r$_d$ − f(q)‖ [m]")
    _log_labels(ax, np.concatenate(errs) if errs else np.zeros(0))
    ax.set_title("Task error (dashed: parameter changes)", fontsize=10.5)
    ax.grid(True, which="both", alpha=0.3)
    _legend(ax)
    return fig


def save(fig: Figure, path: str | Path, *, dpi: int = DPI) -> Path:
    """Write ``fig`` to ``path`` (format from the suffix, e.g. .png, .pdf, .svg)."""
    out = Path(path)
    fig.savefig(out, dpi=dpi)
    return out
