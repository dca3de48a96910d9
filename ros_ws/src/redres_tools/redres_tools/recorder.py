"""The redres recorder: every topic of the contract into a bag, as raw CDR bytes.

Run as a process (the launcher does)::

    python -m redres_tools.recorder --out BAG --custom-data-file F.json \\
        [--ready-file P] [--expected-file E] [--counts-file C]

or use :class:`Recorder` in-process. One rclpy node subscribes with ``raw=True`` to every
topic of :data:`redres_core.topics.TOPIC_TYPES` and appends the serialized messages with
:meth:`redres_tools.bagio.BagWriter.write_raw`; nothing is deserialized on the hot path.
QoS: the contract's reliable / KEEP_ALL / transient-local (a reader that matches a writer
late still gets its history; a *volatile* publisher does not match it), and rclpy's
parameter-events QoS for ``/parameter_events``. Executor: the EventsExecutor, always spun
with a timeout (docs/notes/ros-transport.md, pitfall 1).

Log time of a message = its own stamp (docs/design.md: simulated time), read from the CDR
bytes: every recorded type starts with a ``builtin_interfaces/Time`` (``header.stamp``,
``Clock.clock``, ``ParameterEvent.stamp``), i.e. int32 sec + uint32 nanosec right after
the 4-byte encapsulation header. The bag of a lockstep run is therefore independent of
wall-clock timing. Two exceptions keep it so:

* a message stamped in wall-clock time (a node without ``use_sim_time``: stamp above
  :data:`WALL_CLOCK_NS`, far beyond any simulated time the schema allows) is logged at
  the latest ``/clock`` time seen instead;
* ``/parameter_events`` that only *declare* parameters (no changed or deleted ones: node
  start-up, or any rclpy tool that starts a node, e.g. ``redres param``) are not recorded
  (``--all-parameter-events`` keeps them). Runtime changes are.

Stopping: on SIGINT/SIGTERM, if the expected-counts file (JSON ``{topic: count}``, written
by the launcher once the publishers have stopped) exists, keep spinning until every count
is reached or :data:`EXPECTED_WAIT_S` pass, else drain :data:`DRAIN_S`; then close the bag
(complete and readable), print one JSON line ``{"counts": ..., ...}`` on stdout and write
the same object to ``--counts-file``. A second signal skips the wait. The bag is closed on
every exception too, and flushed every :data:`FLUSH_PERIOD_S` (timer) and by the writer's
own time/size budget, so a SIGKILL loses at most the last chunk (``redres bag repair``).

Exit codes: 0 stopped cleanly, 1 a write failed (bag closed with what it has), 2 bad
arguments (bag exists, unreadable custom data).
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import os
import signal
import struct
import sys
import threading
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from redres_core import topics as T

from redres_tools import bagio

#: stamps at or above this [ns] (~11.6 days) are wall-clock time, not simulated time.
WALL_CLOCK_NS = 10**15
EXPECTED_WAIT_S = 3.0
DRAIN_S = 0.3
FLUSH_PERIOD_S = 0.5
NODE_NAME = "redres_recorder"

_LE = struct.Struct("<iI")
_BE = struct.Struct(">iI")


def stamp_ns(data: bytes | memoryview) -> int:
    """The leading ``builtin_interfaces/Time`` of CDR ``data`` [ns].

    Raises:
        ValueError: not CDR (bad encapsulation header) or too short.
    """
    if len(data) < 12 or data[0] != 0 or data[1] not in (0, 1):
        raise ValueError("not a CDR message with a leading stamp")
    sec, nsec = (_LE if data[1] == 1 else _BE).unpack_from(data, 4)
    return sec * 1_000_000_000 + nsec


def message_class(msgtype: str) -> type:
    """The rclpy message class of ``pkg/msg/Name``."""
    pkg, kind, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{pkg}.{kind}"), name)


def _write_json_atomic(path: Path, obj: Any) -> None:
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    tmp.write_text(json.dumps(obj), encoding="utf-8")
    os.replace(tmp, path)


def _make_executor(context: Any) -> Any:
    try:
        from rclpy.experimental import EventsExecutor
        return EventsExecutor(context=context)
    except Exception:  # pragma: no cover - older rclpy
        from rclpy.executors import SingleThreadedExecutor
        return SingleThreadedExecutor(context=context)


class Recorder:
    """An rclpy node recording raw CDR messages of ``topic_types`` into a new bag.

    Args:
        out: bag directory to create (must not exist).
        custom_data: bag ``custom_data`` (str -> str).
        topic_types: topic -> ROS type to record (default: the whole contract).
        context: rclpy context (initialized by the caller).
        all_parameter_events: also keep declaration-only parameter events.
        node_name: name of the recorder node.
    """

    def __init__(self, out: Path | str, custom_data: Mapping[str, str], *,
                 topic_types: Mapping[str, str] | None = None, context: Any = None,
                 all_parameter_events: bool = False, node_name: str = NODE_NAME) -> None:
        from rclpy.node import Node
        from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile,
                               ReliabilityPolicy, qos_profile_parameter_events)

        self.topic_types = dict(topic_types if topic_types is not None else T.TOPIC_TYPES)
        self.all_parameter_events = all_parameter_events
        self.error: BaseException | None = None
        self.skipped: dict[str, int] = {}
        self.restamped: dict[str, int] = {}
        #: messages found by :meth:`poll` (not announced by an executor event)
        self.polled: dict[str, int] = {}
        self._subs: list[tuple[str, Any, Any]] = []
        self.received: dict[str, int] = {t: 0 for t in self.topic_types}
        self._t0 = time.monotonic()
        self._t0_unix = time.time()
        #: topic -> [wall time of the first message, of the last] [s since start]
        self.arrivals: dict[str, list[float]] = {}
        self.last_clock_ns = 0
        self._written_since_flush = 0
        self._lock = threading.Lock()
        self.writer = bagio.BagWriter(out, custom_data=custom_data, flush_interval_s=0.5)
        self.node = None
        try:
            self.node = Node(node_name, context=context, start_parameter_services=False,
                             enable_rosout=False)
            # the nodes' QoS (redres_ros.common.RELIABLE_ALL): transient-local, so a
            # recorder that matches a writer late still gets every message from its history
            reliable = QoSProfile(history=HistoryPolicy.KEEP_ALL,
                                  reliability=ReliabilityPolicy.RELIABLE,
                                  durability=DurabilityPolicy.TRANSIENT_LOCAL)
            pe = qos_profile_parameter_events
            for topic, msgtype in self.topic_types.items():
                if topic == T.PARAMETER_EVENTS:
                    qos, yaml_qos = pe, bagio.qos_profiles_yaml(
                        history="keep_last", depth=int(pe.depth))
                else:
                    qos, yaml_qos = reliable, bagio.REDRES_QOS_PROFILES
                self.writer.add_topic(topic, msgtype, yaml_qos)
                callback = self._callback(topic)
                sub = self.node.create_subscription(message_class(msgtype), topic,
                                                    callback, qos, raw=True)
                self._subs.append((topic, sub, callback))
            self.node.create_timer(FLUSH_PERIOD_S, self._flush)
        except BaseException:
            self.close()
            raise

    # -- callbacks ------------------------------------------------------------------------
    def _callback(self, topic: str) -> Any:
        write = self.writer.write_raw
        is_clock = topic == T.CLOCK
        is_events = topic == T.PARAMETER_EVENTS
        received = self.received
        arrivals = self.arrivals

        def on_message(data: bytes) -> None:
            if self.error is not None:
                return
            try:
                received[topic] += 1
                now = time.monotonic() - self._t0
                span = arrivals.get(topic)
                if span is None:
                    arrivals[topic] = [now, now]
                else:
                    span[1] = now
                t = stamp_ns(data)
                if is_clock:
                    if t > self.last_clock_ns:
                        self.last_clock_ns = t
                elif t >= WALL_CLOCK_NS or t < 0:
                    # a wall-clock stamp (plant node clock) or a forged negative one: log
                    # it at the last simulated time instead of refusing (and losing) it
                    t = self.last_clock_ns
                    self.restamped[topic] = self.restamped.get(topic, 0) + 1
                if is_events and not self.all_parameter_events and not _is_change(data):
                    self.skipped[topic] = self.skipped.get(topic, 0) + 1
                    return
                write(topic, t, data)
                self._written_since_flush += 1
            except BaseException as err:  # keep the bag; the main loop stops and reports
                self.error = err

        return on_message

    def poll(self) -> int:
        """Take whatever waits in the subscriptions' queues without an executor event.

        A safety net: under heavy CPU load the EventsExecutor was seen to stop running a
        subscription's callback while its messages stayed queued (once in ~30 loaded
        start-ups: 3 of 5 step topics stalled after ~140 messages). Runs with the flush
        timer and while waiting for the expected counts; finds nothing when all is well
        (``polled`` in the report). Returns the number of messages taken.
        """
        taken = 0
        for topic, sub, callback in self._subs:
            while self.error is None:
                try:
                    with sub.handle:
                        got = sub.handle.take_message(sub.msg_type, True)
                except Exception:  # destroyed, or the context is shutting down
                    break
                if got is None:
                    break
                self.polled[topic] = self.polled.get(topic, 0) + 1
                taken += 1
                callback(got[0])
        return taken

    def _flush(self) -> None:
        self.poll()
        if self._written_since_flush and self.error is None and not self.writer.closed:
            self._written_since_flush = 0
            try:
                self.writer.flush()
            except BaseException as err:
                self.error = err

    # -- state ------------------------------------------------------------------------------
    @property
    def counts(self) -> dict[str, int]:
        """Messages written per topic."""
        return self.writer.counts

    def reached(self, expected: Mapping[str, int]) -> bool:
        """Whether every expected count has been written (or exceeded)."""
        counts = self.counts
        return all(counts.get(topic, 0) >= int(n) for topic, n in expected.items())

    def report(self) -> dict[str, Any]:
        """The final JSON report: counts, received, skipped, restamped, error, bag."""
        return {"bag": str(self.writer.path), "counts": self.counts,
                "received": dict(self.received), "skipped": dict(self.skipped),
                "started_unix": round(self._t0_unix, 3),
                "arrivals_s": {t: [round(a, 3), round(b, 3)]
                               for t, (a, b) in self.arrivals.items()},
                "restamped": dict(self.restamped), "polled": dict(self.polled),
                "error": None if self.error is None else f"{type(self.error).__name__}: "
                f"{self.error}"}

    def close(self) -> None:
        """Destroy the node and close the bag (idempotent)."""
        try:
            if self.node is not None:
                self.node.destroy_node()
                self.node = None
        finally:
            self.writer.close()


def _is_change(data: bytes) -> bool:
    """Whether a raw ParameterEvent changes or deletes a parameter (not only declares)."""
    from rcl_interfaces.msg import ParameterEvent
    from rclpy.serialization import deserialize_message

    try:
        msg = deserialize_message(bytes(data), ParameterEvent)
    except Exception:
        return True  # unknown: keep it
    return bool(msg.changed_parameters) or bool(msg.deleted_parameters)


# --------------------------------------------------------------------------------------
# process
# --------------------------------------------------------------------------------------
def _parse_args(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="python -m redres_tools.recorder",
                                description="Record every redres topic into a bag.")
    p.add_argument("--out", required=True, help="bag directory to create")
    p.add_argument("--custom-data-file", help="JSON object str -> str for custom_data")
    p.add_argument("--ready-file", help="written once every subscription exists")
    p.add_argument("--expected-file", help="JSON {topic: count} to wait for when stopping")
    p.add_argument("--counts-file", help="write the final JSON report here")
    p.add_argument("--all-parameter-events", action="store_true",
                   help="also record parameter declarations (node start-up events)")
    p.add_argument("--topics", help="comma-separated subset of the contract's topics")
    p.add_argument("--node-name", default=NODE_NAME)
    return p.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    """Entry point of the recorder process; returns its exit code."""
    args = _parse_args(argv)
    stop = {"signals": 0}

    def on_signal(signum: int, _frame: Any) -> None:
        stop["signals"] += 1

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)

    custom: dict[str, str] = {}
    if args.custom_data_file:
        try:
            loaded = json.loads(Path(args.custom_data_file).read_text(encoding="utf-8"))
            if not isinstance(loaded, dict):
                raise ValueError("not a JSON object")
            custom = {str(k): str(v) for k, v in loaded.items()}
        except (OSError, ValueError) as err:
            print(f"redres recorder: error: custom data file {args.custom_data_file}: {err}",
                  file=sys.stderr)
            return 2
    topic_types = dict(T.TOPIC_TYPES)
    if args.topics:
        wanted = [t.strip() for t in args.topics.split(",") if t.strip()]
        unknown = [t for t in wanted if t not in T.TOPIC_TYPES]
        if unknown:
            print(f"redres recorder: error: unknown topics {unknown}", file=sys.stderr)
            return 2
        topic_types = {t: T.TOPIC_TYPES[t] for t in wanted}

    import rclpy
    from rclpy.signals import SignalHandlerOptions

    context = rclpy.Context()
    rclpy.init(args=[], context=context, signal_handler_options=SignalHandlerOptions.NO)
    rec: Recorder | None = None
    rc = 0
    try:
        try:
            rec = Recorder(args.out, custom, topic_types=topic_types, context=context,
                           all_parameter_events=args.all_parameter_events,
                           node_name=args.node_name)
        except bagio.BagError as err:
            print(f"redres recorder: error: {err}", file=sys.stderr)
            return 2
        executor = _make_executor(context)
        executor.add_node(rec.node)
        if args.ready_file:
            _write_json_atomic(Path(args.ready_file),
                               {"pid": os.getpid(), "node": args.node_name,
                                "topics": sorted(topic_types)})
        while not stop["signals"] and rec.error is None:
            executor.spin_once(timeout_sec=0.05)
        # stopping: wait for what the publishers say they sent, or drain briefly
        expected: dict[str, int] | None = None
        if rec.error is None and args.expected_file:
            expected = _wait_for_file(Path(args.expected_file), 0.0)
        deadline = time.monotonic() + (EXPECTED_WAIT_S if expected is not None else DRAIN_S)
        first = stop["signals"]
        while rec.error is None and stop["signals"] == first and time.monotonic() < deadline:
            if expected is not None and rec.reached(expected):
                break
            rec.poll()
            executor.spin_once(timeout_sec=0.02)
        executor.shutdown()
    finally:
        if rec is not None:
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
