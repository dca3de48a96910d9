"""Benchmark of the ROS graph: lockstep steps per second with the recorder on.

Runs ``redres launch`` on the 5 s linear scenario (dt = 1 ms, 5000 steps; three node
processes plus the recorder) and, in the same run, the round-trip rate of a bare rclpy
JointState ping-pong between two processes (``bench_pingpong.pingpong_rate``, the
transport's ceiling: a lockstep step needs at least one round trip). Prints both and
their ratio. Not a test: nothing is asserted.

Usage: ``.venv/bin/python bench/bench_lockstep.py [--repeat 3] [--duration 5.0]``
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))

from bench_pingpong import pingpong_rate  # noqa: E402


def launch_once(duration: float, domain: int, out: Path) -> dict:
    """One ``redres launch --json``; returns its summary."""
    env = {**os.environ, "ROS_DOMAIN_ID": str(domain),
           "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    res = subprocess.run([str(ROOT / ".venv" / "bin" / "redres"), "launch",
                          str(ROOT / "config" / "linear.yaml"), "-p", f"duration:={duration}",
                          "--json", "--out", str(out)], env=env, capture_output=True,
                         text=True, timeout=600)
    if res.returncode != 0:
        raise SystemExit(f"redres launch failed ({res.returncode}):\n{res.stderr[-2000:]}")
    line = [x for x in res.stdout.splitlines() if x.startswith("{")][-1]
    return json.loads(line)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--duration", type=float, default=5.0)
    parser.add_argument("--domain", type=int, default=171)
    args = parser.parse_args()
    rates, pings = [], []
    with tempfile.TemporaryDirectory(prefix="redres-bench-") as tmp:
        for i in range(args.repeat):
            summary = launch_once(args.duration, args.domain, Path(tmp) / f"bag{i}")
            rates.append(summary["steps"] / summary["wall_s"])
            pings.append(pingpong_rate("events", 3000, args.domain + 1))
    steps = statistics.median(rates)
    ping = statistics.median(pings)
    print(f"lockstep, 5 s linear scenario at dt = 1 ms, recorder on, median of {args.repeat}")
    print(f"  redres launch      : {steps:7.0f} steps/s  ({steps / 1000:.2f}x real time)"
          f"  runs: {', '.join(f'{r:.0f}' for r in rates)}")
    print(f"  ping-pong ceiling  : {ping:7.0f} round trips/s (EventsExecutor, 2 processes)"
          f"  runs: {', '.join(f'{r:.0f}' for r in pings)}")
    print(f"  ratio              : {steps / ping:.2f} steps per round trip of the ceiling")


if __name__ == "__main__":
    main()
