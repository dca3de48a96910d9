"""Running the grid's cells: headless in a process pool (:func:`run_headless_task`) or
sequentially through ``redres launch`` (``--ros``, :func:`run_ros_task`); :func:`run_grid`.

Each run is kept as a bag under ``<out>/bags/<run id>``; its metrics
(:func:`~redres_analysis.study.metrics.run_metrics`) and the seed's single-run figures are
made in the worker.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import time
from collections.abc import Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from redres_core.errors import RedresError

from .figures import _render_single
from .grid import RunSpec
from .metrics import run_metrics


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
    from redres_analysis.analysis import series_from_run
    from redres_bag.headless import write_sim_bag
    from redres_core.params import load_scenario
    from redres_core.sim import run_headless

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
    from redres_analysis.analysis import series_from_bag
    from redres_bag import read_bag
    from redres_core.params import load_scenario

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
