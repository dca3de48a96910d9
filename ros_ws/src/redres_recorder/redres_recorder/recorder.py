"""The redres recorder process: every topic of the contract into a bag, as raw CDR bytes,
from the launch's own publishers only.

Run as a process (the launcher does)::

    python -m redres_recorder.recorder --out BAG --custom-data-file F.json \\
        [--ready-file P] [--expected-file E] [--counts-file C] \\
        [--members-file M] [--start-on-clock]

(also the ``redres_recorder`` executable). This module is the process around the
:class:`Recorder` node: arguments (:func:`check_args`), the ready file
(:func:`open_recorder`), signals, the expected-counts wait and the final report
(:func:`close_recorder`). The recording itself is split by job:

* :mod:`redres_recorder.recorder_node`: the node (subscriptions, taking, writing, counts,
  finish/drain, report);
* :mod:`redres_recorder.rawtake`: the raw take of a message with its publisher's GID;
* :mod:`redres_recorder.identity`: whose publisher it is (members file, GID -> pid bits);
* :mod:`redres_recorder.logtime`: its log time from the CDR bytes.

Their public names are re-exported here, so ``from redres_recorder.recorder import
Recorder, gid_pid16, ...`` keeps working.

``--members-file``: JSON ``{"nodes": {node name: pid}}``, written by the launcher once it
has started the nodes (may appear later); only these nodes in these processes are recorded
(:mod:`redres_recorder.identity`). ``--start-on-clock``: the bag is created at the first
accepted ``/clock`` (no run, no bag).

Stopping: on SIGINT/SIGTERM, if the expected-counts file (JSON ``{topic: count}``, written
by the launcher once the publishers have stopped) exists, keep taking until every count
is reached or :data:`EXPECTED_WAIT_S` pass without a new message
(:meth:`Recorder.finish`), else drain :data:`DRAIN_S`; then close the bag
(complete and readable), print one JSON line ``{"counts": ..., ...}`` on stdout and write
the same object to ``--counts-file``. A second signal skips the wait. The bag is closed on
every exception too, and flushed every :data:`FLUSH_PERIOD_S` and by the writer's own
time/size budget, so a SIGKILL loses at most the last chunk (``redres bag repair``).

Exit codes: 0 stopped cleanly, 1 a write failed (bag closed with what it has), 2 bad
arguments (bag exists, unreadable custom data or members file).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import sys
import time
from pathlib import Path
from typing import Any

import redres_bag as bagio
from redres_recorder.identity import (
    FASTDDS_VENDOR,
    PENDING_MAX_S,
    RETRY_PERIOD_S,
    PublisherGate,
    gid_pid16,
    read_members,
)
from redres_recorder.logtime import WALL_CLOCK_NS, is_change, stamp_ns
from redres_recorder.rawtake import RawTaker
from redres_recorder.recorder_node import (
    DRAIN_S,
    EXPECTED_WAIT_S,
    FLUSH_PERIOD_S,
    NODE_NAME,
    RECORDED_TYPES,
    ROSOUT,
    TAKE_BATCH_S,
    Recorder,
    message_class,
)

__all__ = [
    "DRAIN_S", "EXPECTED_WAIT_S", "FASTDDS_VENDOR", "FLUSH_PERIOD_S", "NODE_NAME",
    "PENDING_MAX_S", "RECORDED_TYPES", "RETRY_PERIOD_S", "ROSOUT", "TAKE_BATCH_S",
    "WALL_CLOCK_NS", "PublisherGate", "RawTaker", "Recorder", "check_args",
    "close_recorder", "gid_pid16", "is_change", "main", "message_class", "open_recorder",
    "read_members", "stamp_ns",
]


def _write_json_atomic(path: Path, obj: Any) -> None:
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    tmp.write_text(json.dumps(obj), encoding="utf-8")
    os.replace(tmp, path)


def _parse_args(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="python -m redres_recorder.recorder",
                                description="Record every redres topic into a bag.")
    p.add_argument("--out", required=True, help="bag directory to create")
    p.add_argument("--custom-data-file", help="JSON object str -> str for custom_data")
    p.add_argument("--ready-file", help="written once every subscription exists")
    p.add_argument("--expected-file", help="JSON {topic: count} to wait for when stopping")
    p.add_argument("--counts-file", help="write the final JSON report here")
    p.add_argument("--members-file",
                   help="JSON {\"nodes\": {name: pid}} of the launch (may appear later): "
                        "record only these nodes in these processes, count the rest")
    p.add_argument("--start-on-clock", action="store_true",
                   help="create the bag at the first accepted /clock (no run, no bag)")
    p.add_argument("--all-parameter-events", action="store_true",
                   help="also record parameter declarations (node start-up events)")
    p.add_argument("--topics", help="comma-separated subset of the contract's topics")
    p.add_argument("--node-name", default=NODE_NAME)
    return p.parse_args(argv)


def check_args(argv: list[str] | None) -> argparse.Namespace:
    """The executable's arguments, checked; ``custom`` and ``topic_types`` added.

    Raises:
        SystemExit: bad arguments (exit 2, one line on stderr).
    """
    args = _parse_args(argv)
    args.custom = {}
    if args.custom_data_file:
        try:
            loaded = json.loads(Path(args.custom_data_file).read_text(encoding="utf-8"))
            if not isinstance(loaded, dict):
                raise ValueError("not a JSON object")
            args.custom = {str(k): str(v) for k, v in loaded.items()}
        except (OSError, ValueError) as err:
            print(f"redres recorder: error: custom data file {args.custom_data_file}: {err}",
                  file=sys.stderr)
            raise SystemExit(2) from err
    args.topic_types = dict(RECORDED_TYPES)
    if args.topics:
        wanted = [t.strip() for t in args.topics.split(",") if t.strip()]
        unknown = [t for t in wanted if t not in RECORDED_TYPES]
        if unknown:
            print(f"redres recorder: error: unknown topics {unknown}", file=sys.stderr)
            raise SystemExit(2)
        args.topic_types = {t: RECORDED_TYPES[t] for t in wanted}
    if args.members_file:
        try:
            read_members(Path(args.members_file))
        except ValueError as err:
            print(f"redres recorder: error: {err}", file=sys.stderr)
            raise SystemExit(2) from err
    return args


def open_recorder(args: argparse.Namespace, context: Any = None) -> Recorder:
    """The recorder of checked ``args`` (:func:`check_args`) on ``context`` (initialised by
    the caller; None: rclpy's default, e.g. a process that hosts it next to the nodes,
    ``redres_ros.compose``), its ready file written.

    Raises:
        SystemExit: the bag cannot be created (exit 2, one line on stderr).
    """
    try:
        rec = Recorder(args.out, args.custom, topic_types=args.topic_types, context=context,
                       all_parameter_events=args.all_parameter_events,
                       node_name=args.node_name, members_file=args.members_file,
                       start_on_clock=args.start_on_clock)
    except bagio.BagError as err:
        print(f"redres recorder: error: {err}", file=sys.stderr)
        raise SystemExit(2) from err
    if args.ready_file:
        _write_json_atomic(Path(args.ready_file),
                           {"pid": os.getpid(), "node": args.node_name,
                            "topics": sorted(args.topic_types)})
    return rec


def close_recorder(rec: Recorder, args: argparse.Namespace) -> int:
    """Close the bag, print the JSON report, write ``--counts-file``; the exit code (1: a
    write failed)."""
    rc = 0
    try:
        rec.close()
    except bagio.BagError as err:
        if rec.error is None:
            rec.error = err
    report = rec.report()
    if rec.error is not None:
        rc = 1
        print(f"redres recorder: error: {report['error']}", file=sys.stderr)
    print(json.dumps(report), flush=True)
    if args.counts_file:
        try:
            _write_json_atomic(Path(args.counts_file), report)
        except OSError as err:
            print(f"redres recorder: error: counts file: {err}", file=sys.stderr)
            rc = 1
    return rc


def main(argv: list[str] | None = None) -> int:
    """Entry point of the recorder process; returns its exit code."""
    stop = {"signals": 0}

    def on_signal(signum: int, _frame: Any) -> None:
        stop["signals"] += 1

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    try:
        args = check_args(argv)
    except SystemExit as err:
        return int(err.code or 0)

    import rclpy
    from rclpy.signals import SignalHandlerOptions

    context = rclpy.Context()
    rclpy.init(args=[], context=context, signal_handler_options=SignalHandlerOptions.NO)
    rec: Recorder | None = None
    rc = 0
    try:
        try:
            rec = open_recorder(args, context)
        except SystemExit as err:
            return int(err.code or 0)
        while not stop["signals"] and rec.error is None:
            rec.spin_once(0.05)
        # stopping: wait for what the publishers say they sent, or drain briefly
        expected: dict[str, int] | None = None
        if rec.error is None and args.expected_file:
            expected = _wait_for_file(Path(args.expected_file), 0.0)
        first = stop["signals"]
        rec.finish(expected, lambda: stop["signals"] != first)
    finally:
        if rec is not None:
            rc = close_recorder(rec, args)
        rclpy.try_shutdown(context=context)
    return rc


def _wait_for_file(path: Path, timeout: float) -> dict[str, int] | None:
    """The JSON {topic: count} at ``path`` if it appears within ``timeout`` s, else None."""
    deadline = time.monotonic() + timeout
    while True:
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
            if isinstance(data, dict):
                return {str(k): int(v) for k, v in data.items()
                        if isinstance(v, (int, float)) and math.isfinite(v)}
            return None
        except FileNotFoundError:
            pass
        except (OSError, ValueError):
            return None
        if time.monotonic() >= deadline:
            return None
        time.sleep(0.01)


if __name__ == "__main__":
    sys.exit(main())
