"""Bag read speed: redres_bag.read_bag against rosbags' AnyReader on the same 5 s bag.

Prints figures and their ratio (median of 5 each, same run); asserts nothing.

    .venv/bin/python bench/bench_bag_read.py
"""

from __future__ import annotations

import statistics
import sys
import tempfile
import time
from pathlib import Path

from rosbags.highlevel import AnyReader

import redres_bag
from redres_core.params import load_scenario
from redres_core.sim import run_headless

REPO = Path(__file__).resolve().parents[1]


def _time(fn, n: int = 5) -> float:
    fn()  # warm-up (type compilation, caches)
    out = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return statistics.median(out)


def _anyreader(bag: Path) -> int:
    count = 0
    with AnyReader([bag]) as reader:
        for conn, _, raw in reader.messages():
            reader.deserialize(raw, conn.msgtype)
            count += 1
    return count


def main() -> int:
    from redres_bag.headless import write_sim_bag

    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / "bag"
        run = run_headless(load_scenario(REPO / "config" / "linear.yaml"))
        write_sim_bag(run, bag, scenario="linear")
        total = sum(redres_bag.read_bag(bag).counts.values())
        ours = _time(lambda: redres_bag.read_bag(bag))
        theirs = _time(lambda: _anyreader(bag))
    print(f"bag of a 5 s run at 1 kHz: {total} messages")
    print(f"  redres_bag.read_bag            median {ours:.3f} s ({total / ours:,.0f} msg/s)")
    print(f"  rosbags AnyReader.deserialize  median {theirs:.3f} s ({total / theirs:,.0f} msg/s)")
    print(f"  ratio AnyReader / read_bag     {theirs / ours:.1f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
