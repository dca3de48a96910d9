"""An rclpy participant inside the test process, to play the parts of the graph around one
real redres node (fake plant, fake controller, hostile publisher) and to listen to it.

- :class:`Harness` (context manager): its own rclpy Context on a given ROS_DOMAIN_ID
  (localhost discovery), publishers with the contract's QoS
  (``redres_ros.common.RELIABLE_ALL``), subscriptions that collect messages into lists,
  ``spin_until(cond)`` with a finite timeout (the EventsExecutor pitfall), and an
  :class:`rclpy.parameter_client.AsyncParameterClient` per remote node.
- :func:`node_params_file` writes a resolved scenario as the nodes' params file (as the
  launcher does), :func:`start_node` starts one node executable from it with its
  statistics in ``stats_dir``, :func:`read_stats` reads them back after it stopped.
- builders of well-formed and malformed messages.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from rosutil import BIN, Procs, ros_env

_NS = 1_000_000_000
_PROFILE: Path | None = None


def dds_profile() -> Path:
    """The launcher's Fast DDS profile (fast initial discovery, 100 ms heartbeats) as a
    file, for the nodes started directly and for the test process's participants."""
    global _PROFILE
    if _PROFILE is None:
        import tempfile

        from redres_cli.launcher import DDS_PROFILE_XML

        fd, name = tempfile.mkstemp(prefix="redres-test-dds-", suffix=".xml")
        os.write(fd, DDS_PROFILE_XML.encode())
        os.close(fd)
        _PROFILE = Path(name)
    return _PROFILE


class Harness:
    """rclpy context + node + executor of the test process on ``domain_id``."""

    def __init__(self, domain_id: int, name: str = "redres_test_harness", *,
                 executor: str = "events") -> None:
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        # read by Fast DDS when the process creates its first participant
        os.environ.setdefault("FASTRTPS_DEFAULT_PROFILES_FILE", str(dds_profile()))
        import rclpy
        from rclpy.experimental import EventsExecutor
        from rclpy.node import Node
        from rclpy.signals import SignalHandlerOptions

        self._rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(args=[], context=self.context, domain_id=int(domain_id),
                   signal_handler_options=SignalHandlerOptions.NO)
        self.node = Node(name, context=self.context, enable_rosout=False,
                         start_parameter_services=False)
        if executor == "events":
            self.executor = EventsExecutor(context=self.context)
        else:   # a thread next to another rclpy context: the wait-set executor
            from rclpy.executors import SingleThreadedExecutor
            self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.received: dict[str, list[Any]] = {}
        self._pubs: dict[str, Any] = {}
        self.published: dict[str, int] = {}

    # -- endpoints --------------------------------------------------------------------------
    def publisher(self, topic: str, msg_type: type) -> Any:
        from redres_ros.common import RELIABLE_ALL

        if topic not in self._pubs:
            self._pubs[topic] = self.node.create_publisher(msg_type, topic, RELIABLE_ALL)
            self.published.setdefault(topic, 0)
        return self._pubs[topic]

    def publish(self, topic: str, msg: Any) -> None:
        self._pubs[topic].publish(msg)
        self.published[topic] = self.published.get(topic, 0) + 1

    def listen(self, topic: str, msg_type: type,
               callback: Callable[[Any], None] | None = None, qos: Any = None) -> list[Any]:
        """Subscribe (reliable, keep-all, transient-local unless ``qos`` says otherwise)."""
        from redres_ros.common import RELIABLE_ALL

        box: list[Any] = self.received.setdefault(topic, [])

        def on_msg(msg: Any) -> None:
            box.append(msg)
            if callback is not None:
                callback(msg)

        self.node.create_subscription(msg_type, topic, on_msg, qos or RELIABLE_ALL)
        return box

    def param_client(self, node_name: str) -> Any:
        from rclpy.parameter_client import AsyncParameterClient

        return AsyncParameterClient(self.node, node_name)

    # -- waiting ----------------------------------------------------------------------------
    def spin(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=min(0.01, max(1e-4, end - time.monotonic())))

    def spin_until(self, cond: Callable[[], Any], timeout: float, what: str = "condition",
                   check: Callable[[], None] | None = None) -> Any:
        deadline = time.monotonic() + timeout
        while True:
            value = cond()
            if value:
                return value
            if check is not None:
                check()
            if time.monotonic() > deadline:
                raise AssertionError(f"timed out after {timeout} s waiting for {what}")
            self.executor.spin_once(timeout_sec=0.01)

    def call(self, future: Any, timeout: float = 5.0,
             again: Callable[[], Any] | None = None, what: str = "") -> Any:
        """The result of a service future; ``again()`` re-sends the request once if no
        answer came within ``timeout`` / 2 (counted in ``self.resent``)."""
        half = timeout / 2 if again is not None else timeout
        self.executor.spin_until_future_complete(future, timeout_sec=half)
        if not future.done() and again is not None:
            self.resent = getattr(self, "resent", 0) + 1
            future = again()
            self.executor.spin_until_future_complete(future, timeout_sec=half)
        if not future.done():
            raise AssertionError(f"no answer from the parameter service {what}")
        return future.result()

    def wait_matched(self, topics: Iterable[str], timeout: float = 20.0,
                     check: Callable[[], None] | None = None) -> None:
        """Until every publisher of ``topics`` has a subscriber."""
        topics = list(topics)
        self.spin_until(lambda: all(self._pubs[t].get_subscription_count() >= 1
                                    for t in topics), timeout, f"subscribers of {topics}",
                        check)

    def close(self) -> None:
        try:
            self.executor.shutdown()
        except Exception:
            pass
        try:
            self.node.destroy_node()
        except Exception:
            pass
        try:
            self._rclpy.shutdown(context=self.context)
        except Exception:
            pass

    def __enter__(self) -> Harness:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# --------------------------------------------------------------------------------------
# nodes started directly
# --------------------------------------------------------------------------------------
def node_params_file(path: Path, scenario: Path, overrides: Sequence[str] = (), *,
                     use_sim_time: bool = True) -> dict[str, Any]:
    """Write the resolved scenario + overrides as a params file; return the flat dict.

    The nodes configure and activate themselves (``autostart`` true) unless the overrides
    say otherwise: most tests drive a running graph, not the lifecycle."""
    from redres_core.params import load_scenario, to_params_yaml

    params = load_scenario(scenario, ["autostart:=true", *overrides])
    path.write_text(to_params_yaml(params, use_sim_time=use_sim_time), encoding="utf-8")
    return params


def start_node(procs: Procs, name: str, params_file: Path, domain_id: int,
               stats_dir: Path, extra_env: Mapping[str, str] | None = None) -> Any:
    """Start node executable ``name`` with ``params_file`` on ``domain_id``."""
    stats_dir.mkdir(parents=True, exist_ok=True)
    env = ros_env(domain_id, {"REDRES_STATS_DIR": str(stats_dir),
                              "FASTRTPS_DEFAULT_PROFILES_FILE": str(dds_profile()),
                              **(extra_env or {})})
    return procs.start(name, [str(BIN / name), "--ros-args", "--params-file",
                              str(params_file)], env)


def read_stats(stats_dir: Path, name: str) -> dict[str, Any]:
    return json.loads((stats_dir / f"{name}.json").read_text(encoding="utf-8"))


# --------------------------------------------------------------------------------------
# messages
# --------------------------------------------------------------------------------------
def stamp(t_ns: int, *, sec: int | None = None, nanosec: int | None = None) -> Any:
    from builtin_interfaces.msg import Time

    s, n = divmod(int(t_ns), _NS)
    return Time(sec=s if sec is None else sec, nanosec=n if nanosec is None else nanosec)


def clock(t_ns: int, **kw: int) -> Any:
    from rosgraph_msgs.msg import Clock

    msg = Clock()
    msg.clock = stamp(t_ns, **kw)
    return msg


def joint_state(t_ns: int, names: Sequence[str], position: Sequence[float],
                velocity: Sequence[float], effort: Sequence[float], **kw: int) -> Any:
    from sensor_msgs.msg import JointState

    msg = JointState()
    msg.header.stamp = stamp(t_ns, **kw)
    msg.name = list(names)
    msg.position = [float(x) for x in position]
    msg.velocity = [float(x) for x in velocity]
    msg.effort = [float(x) for x in effort]
    return msg


def reference(t_ns: int, rd: Sequence[float], rd_dot: Sequence[float],
              rd_ddot: Sequence[float], s_sdot: Sequence[float] = (0.0, 0.0), *,
              joint_names: Sequence[str] = ("x", "y"), n_points: int = 1, **kw: int) -> Any:
    from builtin_interfaces.msg import Duration
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    msg = JointTrajectory()
    msg.header.stamp = stamp(t_ns, **kw)
    msg.joint_names = list(joint_names)
    points = []
    for _ in range(n_points):
        p = JointTrajectoryPoint()
        p.positions = [float(x) for x in rd]
        p.velocities = [float(x) for x in rd_dot]
        p.accelerations = [float(x) for x in rd_ddot]
        p.effort = [float(x) for x in s_sdot]
        sec, nsec = divmod(max(0, int(t_ns)), _NS)
        p.time_from_start = Duration(sec=sec, nanosec=nsec)
        points.append(p)
    msg.points = points
    return msg


def diag_status(msgs: Sequence[Any], node: str) -> list[tuple[int, str, dict[str, str]]]:
    """``(level, message, values)`` of every status named ``node`` in DiagnosticArrays."""
    out = []
    for m in msgs:
        for s in m.status:
            if s.name == node:
                out.append((s.level[0] if isinstance(s.level, bytes) else int(s.level),
                            s.message, {kv.key: kv.value for kv in s.values}))
    return out


# --------------------------------------------------------------------------------------
# the plant's run facts and the watchdog's held steps, read back independently
# --------------------------------------------------------------------------------------
#: joint damping of the plant's safe behaviour, as docs/robustness.md states it [N m s/rad]
SAFE_DAMPING_DOC = 20.0


def plant_facts_records(diagnostics: Sequence[Any]) -> list[tuple[Any, Any]]:
    """``(record, RunFacts)`` of every ``redres_sim`` status of a bag, in bag order; every
    one of them must carry the facts (``redres_core.verdict.FACTS_KEY``)."""
    from redres_core.verdict import FACTS_KEY, RunFacts

    out = []
    for rec in diagnostics:
        if rec.name != "redres_sim":
            continue
        assert FACTS_KEY in rec.values, (rec.t_ns, rec.message, sorted(rec.values))
        out.append((rec, RunFacts.from_json(rec.values[FACTS_KEY])))
    return out


def final_plant_facts(diagnostics: Sequence[Any]) -> tuple[Any, Any]:
    """The plant's final status and its facts: the one and only status that says the run
    ended (complete, diverged or interrupted), which is also its last one; every status
    before it says ``complete`` false."""
    recs = plant_facts_records(diagnostics)
    assert recs, "no redres_sim status in the bag"
    ended = [i for i, (_, f) in enumerate(recs) if f.complete or f.interrupted]
    assert ended == [len(recs) - 1], [(r.t_ns, r.message, f) for r, f in recs]
    return recs[-1]


def held_rows(js: Any, damping: float = SAFE_DAMPING_DOC) -> np.ndarray:
    """Which plant steps of a recorded run the watchdog held, from the bag alone.

    ``joint_states`` row i + 1 carries the torque applied over step i; a held step applies
    ``-damping * v_i`` (v_i: the velocity of row i), bit for bit. Returns a bool array,
    one entry per step (len(js) - 1).
    """
    return np.array([np.array_equal(js.effort[i + 1], -damping * js.velocity[i])
                     for i in range(len(js) - 1)], dtype=bool)


def runs_of(mask: np.ndarray) -> int:
    """Number of maximal runs of True in ``mask`` (watchdog engagements: one per run of
    consecutive held steps)."""
    m = np.asarray(mask, dtype=bool)
    return int(np.count_nonzero(m[1:] & ~m[:-1]) + (1 if m.size and m[0] else 0))
