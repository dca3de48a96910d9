#!/usr/bin/env python3
"""Time the full seed study headless, end to end: ``redres study`` on config/study.yaml.

72 grid runs (3 paths x gravity x damping x 6 k) + 12 literal-J# runs at k = 20, each
written as a bag, its metrics and the seed's single-run figures made in the worker; then
the overlay figures, the claim verdicts and the report (Markdown + self-contained HTML).

Prints: total [s], runs phase [s], per-run wall [s] (runs phase / runs) and per-run worker
time [s] (mean over runs of simulate + bag + metrics + figures, one core), the time of
the figures/report phase, the goal (< 120 s), and the verdict of every claim.

    python bench/bench_study.py                 # default jobs = os.cpu_count()
    python bench/bench_study.py --jobs 1 --keep out/   # keep the study folder
    python bench/bench_study.py --json bench.json
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
GOAL_S = 120.0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--grid", default=str(REPO / "config" / "study.yaml"))
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--keep", help="keep the study in this (new) folder")
    parser.add_argument("--json", help="write the figures to this JSON file")
    args = parser.parse_args(argv)

    from redres_analysis.study import CONFIRMED, run_study

    tmp = None
    if args.keep:
        out = Path(args.keep)
    else:
        tmp = tempfile.mkdtemp(prefix="bench_study_")
        out = Path(tmp) / "study"
    t0 = time.perf_counter()
    try:
        result = run_study(args.grid, out, jobs=args.jobs, progress=True)
        total = time.perf_counter() - t0
        rows = result.rows
        n = len(rows)
        worker = [float(r.get("run_s", 0.0)) for r in rows]
        sim = [float(r.get("sim_s", 0.0) or 0.0) for r in rows]
        t = result.timings
        report_s = t.get("overlays", 0.0) + t.get("report", 0.0)
        figures = len(list((out / "figures").glob("*.png")))
        html_mb = (out / "report.html").stat().st_size / 2**20
        print(f"bench_study: {n} runs ({len(result.failed)} failed), jobs {args.jobs}, "
              f"cpu_count {os.cpu_count()}")
        print(f"  total            {total:7.1f} s   (goal < {GOAL_S:.0f} s: "
              f"{'PASS' if total < GOAL_S else 'FAIL'})")
        print(f"  runs phase       {t['runs']:7.1f} s   ({t['runs'] / max(n, 1):.3f} s per "
              f"run wall, {statistics.mean(worker):.3f} s per run in a worker, of which "
              f"{statistics.mean(sim):.3f} s simulation)")
        print(f"  figures+report   {report_s:7.1f} s   (overlays {t.get('overlays', 0):.1f} s, "
              f"claims+report {t.get('report', 0):.2f} s; {figures} figures, "
              f"report.html {html_mb:.1f} MiB)")
        print(f"  validate         {t['validate']:7.1f} s")
        conf = [v for v in result.verdicts if v.status == CONFIRMED]
        print(f"  claims: {len(conf)} confirmed of {len(result.verdicts)}")
        for v in result.verdicts:
            print(f"    {v.id:<11} {v.status:<14} {v.detail}")
        print(f"  which k: {result.advice}")
        if args.keep:
            print(f"  study kept in {out}")
        if args.json:
            Path(args.json).write_text(json.dumps({
                "total_s": total, "runs": n, "failed": len(result.failed),
                "jobs": args.jobs, "timings": t, "per_run_wall_s": t["runs"] / max(n, 1),
                "per_run_worker_s": statistics.mean(worker),
                "per_run_sim_s": statistics.mean(sim), "report_s": report_s,
                "figures": figures,
                "claims": {v.id: v.status for v in result.verdicts}}, indent=1))
        return 0 if not result.failed else 1
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
