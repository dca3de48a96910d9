"""Message conversion, QoS, run statistics and the Jazzy-style node ``main`` of redres.

Times are integer nanoseconds end to end (``stamp_ns``), converted to seconds only by
:func:`redres_core.topics.ns_to_s`, so the graph computes the same floats as the headless
simulator.
"""

from __future__ import annotations

import array
import json
import os
import sys
import time
from collections import Counter
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import rclpy
from builtin_interfaces.msg import Time
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.task import Future
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from redres_core.errors import RedresError
from sensor_msgs.msg import JointState

#: QoS of every redres step topic: reliable, KEEP_ALL, TRANSIENT_LOCAL. Transient-local
#: because with volatile durability a message published as soon as the *writer* sees its
#: reader can still be lost while the reader has not matched the writer yet (11 of 30
#: fresh lockstep start-ups lost a step-0 message, docs/notes/ros-transport.md §6); a
#: transient-local reader gets it from the writer's history when it matches. Volatile
#: readers (a viewer) stay compatible and simply see live data.
RELIABLE_ALL = QoSProfile(history=HistoryPolicy.KEEP_ALL, depth=1,
                          reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.TRANSIENT_LOCAL)

#: spin timeout [s]: the EventsExecutor never runs a callback when spun without one
#: (docs/notes/ros-transport.md, pitfall 1)
SPIN_TIMEOUT_S = 0.5

#: exit codes of the node executables
EXIT_OK, EXIT_CONFIG, EXIT_TIMEOUT, EXIT_FAILED = 0, 2, 3, 1

_NS = 1_000_000_000


def stamp_ns(stamp: Time) -> int:
    """A ``builtin_interfaces/Time`` as integer nanoseconds."""
    return stamp.sec * _NS + stamp.nanosec


def to_stamp(t_ns: int) -> Time:
    """Integer nanoseconds as a ``builtin_interfaces/Time``."""
    sec, nanosec = divmod(int(t_ns), _NS)
    return Time(sec=sec, nanosec=nanosec)


def f64(values: Sequence[float] | np.ndarray) -> array.array:
    """A float64 ``array.array``: the fast path of rclpy's sequence<double> setters."""
    return array.array("d", values)


def joint_state(t_ns: int, names: Sequence[str], position: Sequence[float] | np.ndarray,
                velocity: Sequence[float] | np.ndarray,
                effort: Sequence[float] | np.ndarray) -> JointState:
    """A fully filled JointState (no empty arrays; see the rclpy/rosbags pitfall)."""
    msg = JointState()
    msg.header.stamp = to_stamp(t_ns)
    msg.name = list(names)
    msg.position = f64(position)
    msg.velocity = f64(velocity)
    msg.effort = f64(effort)
    return msg


class Stats:
    """Per-topic counts of published and dropped messages, written as JSON at exit.

    The file is ``$REDRES_STATS_DIR/<node>.json`` when that variable is set; the launcher
    compares these counts with what the recorder wrote.
    """

    def __init__(self, node_name: str) -> None:
        self.node_name = node_name
        self.published: Counter[str] = Counter()
        self.dropped: Counter[str] = Counter()
        self.extra: dict[str, Any] = {}
        self.exit_reason = ""

    def to_dict(self) -> dict[str, Any]:
        """The JSON document."""
        return {"node": self.node_name, "published": dict(self.published),
                "dropped": dict(self.dropped), "exit_reason": self.exit_reason,
                **self.extra}

    def write(self) -> Path | None:
        """Write atomically to ``$REDRES_STATS_DIR/<node>.json``; return the path."""
        folder = os.environ.get("REDRES_STATS_DIR")
        if not folder:
            return None
        path = Path(folder) / f"{self.node_name}.json"
        tmp = path.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(self.to_dict()), encoding="utf-8")
        tmp.replace(path)
        return path


class Throttle:
    """At most one report per ``period_s`` of wall time per key."""

    def __init__(self, period_s: float = 1.0) -> None:
        self.period_s = period_s
        self._last: dict[str, float] = {}

    def ready(self, key: str) -> bool:
        """Whether a report for ``key`` may go out now."""
        now = time.monotonic()
        if now - self._last.get(key, -1e9) >= self.period_s:
            self._last[key] = now
            return True
        return False


def make_executor() -> rclpy.executors.Executor:
    """The EventsExecutor (about 3x the SingleThreadedExecutor's rate here).

    ``REDRES_EXECUTOR=single`` selects rclpy's SingleThreadedExecutor instead.
    """
    if os.environ.get("REDRES_EXECUTOR", "events") == "single":
        return rclpy.executors.SingleThreadedExecutor()
    from rclpy.experimental import EventsExecutor

    return EventsExecutor()


def run_node(name: str, factory: Callable[[], Node],
             args: Sequence[str] | None = None) -> int:
    """Create the node, spin it until it is done or shut down; return the exit code.

    Follows ros2/demos (jazzy): ``rclpy.init(args=args)``, spin in ``try``, catch
    ``KeyboardInterrupt``/``ExternalShutdownException``, ``rclpy.try_shutdown()`` in
    ``finally``. A node may expose ``done`` (an ``rclpy.task.Future`` whose result is the
    exit code) to end on its own, and ``stats`` (:class:`Stats`), written at exit.
    """
    rclpy.init(args=args)
    node: Node | None = None
    code = EXIT_OK
    try:
        node = factory()
        executor = make_executor()
        executor.add_node(node)
        done = getattr(node, "done", None)
        if done is None:
            done = Future()
        while rclpy.ok() and not done.done():
            executor.spin_until_future_complete(done, timeout_sec=SPIN_TIMEOUT_S)
        if done.done():
            code = int(done.result())
    except (KeyboardInterrupt, ExternalShutdownException):
        code = EXIT_OK
        if node is not None and hasattr(node, "stats") and not node.stats.exit_reason:
            node.stats.exit_reason = "shutdown"
    except RedresError as err:
        print(f"[{name}] error: {err}", file=sys.stderr, flush=True)
        code = EXIT_CONFIG
    finally:
        if node is not None:
            stats = getattr(node, "stats", None)
            if stats is not None:
                stats.write()
            node.destroy_node()
        rclpy.try_shutdown()
    return code
