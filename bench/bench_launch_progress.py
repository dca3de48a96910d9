"""What the progress line of `redres launch` costs: steps/s with stderr a terminal (the
probe stays up and reads the plant's /diagnostics) vs a pipe (no progress), alternated.

    .venv/bin/python bench/bench_launch_progress.py [--runs 3] [--duration 5]

Prints each run's steps/s and CPU seconds (the launcher and all its children, from
``getrusage(RUSAGE_CHILDREN)``; less sensitive to a loaded machine than steps/s) and the
ratios of the medians (progress / none).
"""

from __future__ import annotations

import argparse
import os
import pty
import resource
import statistics
import subprocess
import sys
import tempfile
import threading
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
REDRES = Path(sys.executable).parent / "redres"


def _steps_per_s(stdout: str) -> float:
    for line in stdout.splitlines():
        if line.strip().startswith("steps/s"):
            return float(line.split()[1])
    raise RuntimeError(f"no steps/s line in:\n{stdout}")


def _cpu() -> float:
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def one(duration: float, tty: bool, out: Path) -> tuple[float, float]:
    """(steps/s, CPU seconds of the whole launch) of one launch."""
    cpu0 = _cpu()
    rate = _one(duration, tty, out)
    return rate, _cpu() - cpu0


def _one(duration: float, tty: bool, out: Path) -> float:
    cmd = [str(REDRES), "launch", str(REPO / "config" / "linear.yaml"), "--out", str(out),
           "-p", f"duration:={duration}"]
    env = {k: v for k, v in os.environ.items() if k != "ROS_DOMAIN_ID"}
    if not tty:
        r = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
        if r.returncode != 0:
            raise RuntimeError(r.stderr)
        return _steps_per_s(r.stdout)
    master, slave = pty.openpty()
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=slave,
                            stdin=subprocess.DEVNULL, text=True)
    os.close(slave)

    def drain() -> None:
        while True:
            try:
                if not os.read(master, 4096):
                    return
            except OSError:
                return

    t = threading.Thread(target=drain, daemon=True)
    t.start()
    stdout, _ = proc.communicate(timeout=600)
    t.join(5)
    os.close(master)
    if proc.returncode != 0:
        raise RuntimeError(stdout)
    return _steps_per_s(stdout)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--duration", type=float, default=5.0)
    args = ap.parse_args()
    rates: dict[bool, list[float]] = {True: [], False: []}
    cpus: dict[bool, list[float]] = {True: [], False: []}
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.runs):
            for tty in (False, True):
                r, c = one(args.duration, tty, Path(tmp) / f"bag_{i}_{int(tty)}")
                rates[tty].append(r)
                cpus[tty].append(c)
                print(f"run {i} {'progress' if tty else 'none    '}: {r:.0f} steps/s, "
                      f"{c:.2f} CPU s", flush=True)
    med_on, med_off = statistics.median(rates[True]), statistics.median(rates[False])
    cpu_on, cpu_off = statistics.median(cpus[True]), statistics.median(cpus[False])
    print(f"median steps/s: progress {med_on:.0f}, none {med_off:.0f}; "
          f"ratio {med_on / med_off:.3f}")
    print(f"median CPU s: progress {cpu_on:.2f}, none {cpu_off:.2f}; "
          f"ratio {cpu_on / cpu_off:.3f}")


if __name__ == "__main__":
    main()
