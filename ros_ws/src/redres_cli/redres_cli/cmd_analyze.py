"""``redres analyze BAG`` and ``redres compare BAG BAG ...``: figures, metrics, tables.

analyze: reads one bag (no ROS), writes ``tau.png``, ``joints.png``, ``task_error.png``,
``path.png``, ``cond.png`` and ``metrics.json`` (run + segments) to ``<BAG>/analysis``
(or ``--out``), and prints a Markdown table of the run and each segment (split where a
runtime parameter changed).

compare: overlays τ(t) (one subplot per joint, one line per bag) and the task error, and
writes one table (Markdown on stdout, ``compare.json``, ``compare.csv``) with a row per
bag; default output ``compare/<YYYYmmdd-HHMMSS>``; an existing ``--out`` folder and a
single bag are refused (exit 2).

Both show each run's verdict (``outcome``: ``ok``, ``diverged``, ``interrupted`` ...,
:mod:`redres_analysis.bagverdict`) in the header, the tables, the figure titles and the JSON.
"""

from __future__ import annotations

import argparse
import csv
import datetime as _dt
import json
import math
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from redres_cli.cli import EXIT_OK, UsageError
from redres_cli.errors import RedresToolsError

#: figure file -> plots function name, in the order written.
FIGURES: tuple[tuple[str, str], ...] = (
    ("tau.png", "fig_tau"),
    ("joints.png", "fig_joints"),
    ("task_error.png", "fig_task_error"),
    ("path.png", "fig_path"),
    ("cond.png", "fig_cond"),
)

ANALYSIS_DIR = "analysis"


# --------------------------------------------------------------------------------------
# shared helpers
# --------------------------------------------------------------------------------------


def bag_dir(path: str | Path) -> Path:
    """The bag directory of a bag path (the directory, or the .mcap file inside it)."""
    from redres_bag import bag_dir as resolve

    return resolve(path)


def default_analysis_dir(bag: str | Path) -> Path:
    """``<BAG>/analysis``: the analysis stays with its bag."""
    return bag_dir(bag) / ANALYSIS_DIR


def load_series(bag: str | Path, label: str | None = None) -> Any:
    """Read a bag and build its :class:`redres_analysis.analysis.RunSeries`.

    Raises:
        redres_bag.BagFormatError: one line naming the bag and the problem.
    """
    from redres_analysis.analysis import series_from_bag
    from redres_bag import read_bag

    return series_from_bag(read_bag(bag), label=label)


def make_dir(path: Path) -> Path:
    """Create an output folder (and parents), with a one-line error."""
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise RedresToolsError(f"cannot create output folder '{path}': "
                               f"{err.strerror or err}") from err
    return path


def _json_safe(obj: Any) -> Any:
    """NaN -> null, ±inf -> ±1e308 (as ``redres sim --json``)."""
    if isinstance(obj, float) and not math.isfinite(obj):
        return None if math.isnan(obj) else (1e308 if obj > 0 else -1e308)
    if isinstance(obj, dict):
        return {str(k): _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json_safe(v) for v in obj]
    return obj


def write_json(path: Path, obj: Any) -> Path:
    """Write ``obj`` as indented JSON (NaN -> null, inf -> 1e308)."""
    try:
        path.write_text(json.dumps(_json_safe(obj), indent=2) + "\n", encoding="utf-8")
    except OSError as err:
        raise RedresToolsError(f"cannot write '{path}': {err.strerror or err}") from err
    return path


def fmt(x: Any, spec: str = ".4g") -> str:
    """A table cell for a number (``nan`` -> ``–``)."""
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, (int, float)):
        if isinstance(x, float) and math.isnan(x):
            return "–"
        return format(x, spec)
    return str(x)


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    """A GitHub-flavoured Markdown table, columns padded for reading in a terminal."""
    cells = [[str(c).replace("|", "\\|") for c in r] for r in [header, *rows]]
    widths = [max(len(r[i]) for r in cells) for i in range(len(header))]
    line = lambda r: "| " + " | ".join(c.ljust(w) for c, w in zip(r, widths)) + " |"  # noqa: E731
    sep = "|" + "|".join("-" * (w + 2) for w in widths) + "|"
    return "\n".join([line(cells[0]), sep] + [line(r) for r in cells[1:]])


#: (column header, metrics key, format) of the metric columns of every table.
METRIC_COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("max abs τ [N·m]", "max_abs_tau", ".4g"),
    ("rms τ [N·m]", "rms_tau", ".4g"),
    ("max err [m]", "max_task_error", ".3e"),
    ("final err [m]", "final_task_error", ".3e"),
    ("max abs q̇ [rad/s]", "max_abs_qdot", ".4g"),
    ("max cond", "max_cond", ".4g"),
    ("max null-sp. speed [rad/s]", "null_space_speed_max", ".3g"),
    ("effort [N²m²s]", "effort", ".4g"),
)


def _metric_cells(m: dict[str, Any]) -> list[str]:
    return [fmt(m[key], spec) for _, key, spec in METRIC_COLUMNS]


# --------------------------------------------------------------------------------------
# analyze
# --------------------------------------------------------------------------------------


def analysis_table(result: dict[str, Any]) -> str:
    """Markdown table: the run, then one row per segment."""
    from redres_analysis.plots import format_value

    header = ["rows", "t [s]", "k", "changed"] + [h for h, _, _ in METRIC_COLUMNS]
    run = result["run"]
    segs = result["segments"]
    ks = [format_value(float(s["params"]["k"])) for s in segs]
    k_run = " → ".join(dict.fromkeys(ks)) if len(segs) > 1 else (ks[0] if ks else "")
    rows = [["run", f"{0.0 if not segs else segs[0]['t_start']:.3f}–{run['t_end']:.3f}",
             k_run, f"{len(segs) - 1} change(s)" if len(segs) > 1 else "",
             *_metric_cells(run)]]
    if len(segs) > 1:
        for s in segs:
            changed = ", ".join(f"{k} = {format_value(v)}" for k, v in s["changed"].items())
            rows.append([f"segment {s['index']}", f"{s['t_start']:.3f}–{s['t_end']:.3f}",
                         format_value(float(s["params"]["k"])), changed or "(initial)",
                         *_metric_cells(s["metrics"])])
    return markdown_table(header, rows)


def _outcome_text(series: Any) -> str:
    """``outcome ok (headless)`` or ``INTERRUPTED (stopped by a signal after ...)``."""
    v = series.verdict
    mode = series.known_facts.mode
    return f"outcome ok ({mode})" if v.ok else f"{v.headline}, {mode}"


def write_figures(series: Any, out: Path, *, dpi: int) -> list[Path]:
    """Write the single-run figures of :data:`FIGURES` into ``out``."""
    from redres_analysis import plots

    written = []
    for name, func in FIGURES:
        fig = getattr(plots, func)(series)
        written.append(plots.save(fig, out / name, dpi=dpi))
    return written


def cmd_analyze(args: argparse.Namespace) -> int:
    """``redres analyze BAG [--out DIR]``."""
    from redres_analysis.analysis import analyze

    start = time.perf_counter()
    series = load_series(args.bag)
    out = make_dir(Path(args.out) if args.out else default_analysis_dir(args.bag))
    result = analyze(series)
    figures = [] if args.no_plots else write_figures(series, out, dpi=args.dpi)
    result["figures"] = [p.name for p in figures]
    write_json(out / "metrics.json", result)
    p = series.params
    print(f"## redres analyze: {series.label}")
    print()
    print(f"scenario {series.scenario} ({series.source or 'unknown source'}), path "
          f"{p.get('path')}, k = {p['k']:g}, gravity {'on' if p['gravity'] else 'off'}, "
          f"damping {'on' if p['damping'] else 'off'}, pinv {p['pinv']}; "
          f"{result['run']['steps']} steps to t = {result['run']['t_end']:.3f} s; "
          f"{_outcome_text(series)}")
    for w in series.warnings:
        print(f"redres analyze: warning: {series.label}: {w}", file=sys.stderr)
    print()
    print(analysis_table(result))
    print()
    print(f"wrote {out} ({', '.join(result['figures'] + ['metrics.json'])}) in "
          f"{time.perf_counter() - start:.2f} s")
    return EXIT_OK


# --------------------------------------------------------------------------------------
# compare
# --------------------------------------------------------------------------------------


def _labels(bags: Sequence[Path]) -> list[str]:
    """Bag folder names, made unique with their parent folder (then an index)."""
    names = [b.name for b in bags]
    out = []
    for b, name in zip(bags, names, strict=True):
        out.append(f"{b.parent.name}/{name}" if names.count(name) > 1 else name)
    seen: dict[str, int] = {}
    for i, label in enumerate(out):
        if out.count(label) > 1:
            seen[label] = seen.get(label, 0) + 1
            out[i] = f"{label} #{seen[label]}"
    return out


def compare_rows(series: Sequence[Any]) -> list[dict[str, Any]]:
    """One row per run: identification, settings and the run metrics."""
    from redres_analysis.analysis import metrics, verdict_of
    from redres_analysis.plots import param_evolution

    rows = []
    for s in series:
        p = s.params
        m = metrics(s)
        v = verdict_of(s)
        rows.append({
            "label": s.label,
            "bag": str(s.path) if s.path is not None else "",
            "scenario": s.scenario,
            "path": p.get("path"),
            "k": param_evolution(s, "k"),
            "k_initial": float(p["k"]),
            "gravity": param_evolution(s, "gravity"),
            "damping": param_evolution(s, "damping"),
            "pinv": param_evolution(s, "pinv"),
            "changes": len(s.changes),
            "outcome": v["outcome"],
            "outcome_reason": v["outcome_reason"],
            "mode": v["mode"],
            "steps_planned": v["steps_planned"],
            "late_steps": v["late_steps"],
            "held_steps": v["held_steps"],
            "watchdog_engagements": v["watchdog_engagements"],
            "foreign_messages": v["foreign_messages"],
            **m,
        })
    return rows


def compare_table(rows: Sequence[dict[str, Any]]) -> str:
    """Markdown table of :func:`compare_rows`."""
    header = ["bag", "scenario", "path", "k", "gravity", "damping", "pinv", "t_end [s]",
              *[h for h, _, _ in METRIC_COLUMNS], "outcome"]
    body = [[r["label"], r["scenario"], str(r["path"]), r["k"], r["gravity"], r["damping"],
             r["pinv"], fmt(r["t_end"], ".3f"), *_metric_cells(r), _outcome_cell(r)]
            for r in rows]
    return markdown_table(header, body)


def _outcome_cell(row: dict[str, Any]) -> str:
    """``ok`` or ``interrupted: stopped by a signal after 2224 of 5000 steps``."""
    if row["outcome"] == "ok":
        return "ok"
    return f"{row['outcome']}: {row['outcome_reason']}"


def _write_csv(path: Path, rows: Sequence[dict[str, Any]]) -> Path:
    keys = list(rows[0]) if rows else []
    try:
        with open(path, "w", newline="", encoding="utf-8") as fh:
            w = csv.DictWriter(fh, fieldnames=keys)
            w.writeheader()
            for r in rows:
                w.writerow({k: ("" if isinstance(v, float) and math.isnan(v) else v)
                            for k, v in r.items()})
    except OSError as err:
        raise RedresToolsError(f"cannot write '{path}': {err.strerror or err}") from err
    return path


def default_compare_dir(now: _dt.datetime | None = None) -> Path:
    """``compare/<YYYYmmdd-HHMMSS>`` (with a numeric suffix if that exists)."""
    base = Path("compare") / (now or _dt.datetime.now()).strftime("%Y%m%d-%H%M%S")
    path, n = base, 1
    while path.exists():
        n += 1
        path = base.with_name(f"{base.name}_{n}")
    return path


def cmd_compare(args: argparse.Namespace) -> int:
    """``redres compare BAG BAG ... [--out DIR]``."""
    from redres_analysis import plots

    start = time.perf_counter()
    if len(args.bags) < 2:
        raise UsageError(f"compare needs two or more bags, got {len(args.bags)} "
                         f"({args.bags[0]}); use 'redres analyze' for one")
    if args.out and Path(args.out).exists():
        raise UsageError(f"output folder '{args.out}' already exists; refusing to "
                         "overwrite it (give a new --out)")
    bags = [bag_dir(b) for b in args.bags]
    labels = _labels([b.resolve() if b.exists() else b for b in bags])
    series = [load_series(b, label) for b, label in zip(bags, labels, strict=True)]
    out = make_dir(Path(args.out) if args.out else default_compare_dir())
    rows = compare_rows(series)
    figures = []
    if not args.no_plots:
        figures.append(plots.save(plots.fig_overlay_tau(series), out / "tau_overlay.png",
                                  dpi=args.dpi))
        figures.append(plots.save(plots.fig_overlay_error(series),
                                  out / "task_error_overlay.png", dpi=args.dpi))
    write_json(out / "compare.json", {"runs": rows, "figures": [p.name for p in figures]})
    _write_csv(out / "compare.csv", rows)
    print(f"## redres compare: {len(series)} runs")
    print()
    print(compare_table(rows))
    print()
    print(f"wrote {out} ({', '.join([p.name for p in figures] + ['compare.json', 'compare.csv'])}) "
          f"in {time.perf_counter() - start:.2f} s")
    return EXIT_OK


# --------------------------------------------------------------------------------------
# registration
# --------------------------------------------------------------------------------------


def add(sub: Any) -> None:
    """Add ``analyze`` and ``compare`` to the ``redres`` parser."""
    p = sub.add_parser(
        "analyze", help="figures, metrics.json and a metrics table of one bag",
        description="Read a redres bag (no ROS needed) and write figures (tau, joints, "
        "task error, path, cond) and metrics.json (whole run and each segment between "
        "runtime parameter changes); print a Markdown table.")
    p.add_argument("bag", help="bag folder (or the .mcap file in it)")
    p.add_argument("--out", help=f"output folder (default <BAG>/{ANALYSIS_DIR})")
    p.add_argument("--dpi", type=int, default=110, help="figure resolution (default 110)")
    p.add_argument("--no-plots", action="store_true", help="metrics only, no figures")
    p.set_defaults(func=cmd_analyze)

    c = sub.add_parser(
        "compare", help="overlay and tabulate several bags",
        description="Overlay tau(t) (one subplot per joint, one line per bag) and the task "
        "error of several bags, and print one table row per bag (also compare.json and "
        "compare.csv). Bags may be of different scenarios and lengths.")
    c.add_argument("bags", nargs="+", metavar="BAG", help="bag folders (two or more)")
    c.add_argument("--out", help="output folder to create, must not exist (default "
                   "compare/<YYYYmmdd-HHMMSS>)")
    c.add_argument("--dpi", type=int, default=110, help="figure resolution (default 110)")
    c.add_argument("--no-plots", action="store_true", help="table only, no figures")
    c.set_defaults(func=cmd_compare)
