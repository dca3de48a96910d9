"""The recorder (`python -m redres_recorder.recorder`) with real processes on its own
ROS_DOMAIN_ID: a tiny publisher plays a few steps of the topic contract, the bag opens
with bagio.read_bag, rosbags' AnyReader and mcap, log time = the message stamp, and the
bag survives SIGINT (complete), expected counts (waits for them) and SIGKILL (repairable
without loss once flushed)."""

from __future__ import annotations

import json
import os
import signal
import textwrap
import time

import numpy as np
import pytest
from rosutil import PYTHON, Procs, domain, python_child, ros_env, wait_until

import redres_bag as bagio
from redres_core import topics as T
from redres_recorder.recorder import RECORDED_TYPES, ROSOUT, stamp_ns

N = 200

# Publishes N steps of /clock, /joint_states, /redres/reference, /redres/torque,
# /redres/controller_state (t_i = i ms), one parameter change, one declaration-only
# event, one /diagnostics message stamped with wall-clock time. argv: N, delay_s per step,
# [linger_s after the acks, offset added to every /joint_states position[0]].
PUBLISHER = textwrap.dedent("""
    import sys, time
    import rclpy
    from rclpy.node import Node
    from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy,
                           qos_profile_parameter_events)
    from builtin_interfaces.msg import Time
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
    from rcl_interfaces.msg import ParameterEvent, Parameter, ParameterValue
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    n_steps, delay = int(sys.argv[1]), float(sys.argv[2])
    offset = float(sys.argv[4]) if len(sys.argv) > 4 else 0.0
    rclpy.init()
    node = Node("tiny_graph")
    # the contract's QoS (docs/design.md): reliable, KEEP_ALL, transient-local
    qos = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
    pubs = {t: node.create_publisher(c, t, qos) for t, c in (
        ("/clock", Clock), ("/joint_states", JointState), ("/redres/reference", JointTrajectory),
        ("/redres/torque", JointState), ("/redres/controller_state", JointState),
        ("/diagnostics", DiagnosticArray))}
    pe = node.create_publisher(ParameterEvent, "/parameter_events", qos_profile_parameter_events)
    deadline = time.monotonic() + 30
    while any(p.get_subscription_count() < 1 for p in list(pubs.values()) + [pe]):
        if time.monotonic() > deadline:
            sys.exit("no recorder")
        time.sleep(0.01)
    time.sleep(0.2)
    def stamp(i):
        return Time(sec=i // 1000, nanosec=(i % 1000) * 1000000)
    def js(i, names, base):
        m = JointState(); m.header.stamp = stamp(i); m.name = names
        m.position = [base + i, 0.5, 0.25]; m.velocity = [0.1, 0.2, 0.3]
        m.effort = [1.0, 2.0, 3.0]
        return m
    for i in range(n_steps):
        pubs["/clock"].publish(Clock(clock=stamp(i)))
        pubs["/joint_states"].publish(js(i, ["joint1", "joint2", "joint3"], offset))
        r = JointTrajectory(); r.header.stamp = stamp(i); r.joint_names = ["x", "y"]
        p = JointTrajectoryPoint(); p.positions = [1.0 * i, 2.0]; p.velocities = [0.0, 0.0]
        p.accelerations = [0.0, 0.0]; p.effort = [0.5, 0.1]
        p.time_from_start.sec = i // 1000; p.time_from_start.nanosec = (i % 1000) * 1000000
        r.points = [p]
        pubs["/redres/reference"].publish(r)
        pubs["/redres/torque"].publish(js(i, ["joint1", "joint2", "joint3"], 100.0))
        pubs["/redres/controller_state"].publish(js(i, ["a", "b", "c"], 200.0))
        if i == n_steps // 2:
            ev = ParameterEvent(); ev.stamp = stamp(i); ev.node = "/tiny_graph"
            ev.changed_parameters = [
                Parameter(name="k", value=ParameterValue(type=3, double_value=1.5))]
            pe.publish(ev)
            ev2 = ParameterEvent(); ev2.stamp = stamp(i); ev2.node = "/some_tool"
            ev2.new_parameters = [Parameter(name="use_sim_time", value=ParameterValue(type=1))]
            pe.publish(ev2)
            d = DiagnosticArray(); d.header.stamp = node.get_clock().now().to_msg()
            d.status = [DiagnosticStatus(level=b"\\x00", name="tiny", message="ok")]
            pubs["/diagnostics"].publish(d)
        if delay:
            time.sleep(delay)
    # wait (bounded) until the recorder acknowledged everything (as the nodes do)
    from rclpy.duration import Duration
    t_ack = time.monotonic() + 3.0
    for p in list(pubs.values()) + [pe]:
        left = t_ack - time.monotonic()
        if left > 0:
            p.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9)))
    print("published", round(3.0 - (t_ack - time.monotonic()), 3), flush=True)
    time.sleep(float(sys.argv[3]) if len(sys.argv) > 3 else 0.5)
""")


def test_stamp_is_first_in_every_contract_type():
    """The first 8 bytes after the CDR header are int32 sec + uint32 nanosec, for every
    type the recorder records (header.stamp, Clock.clock, ParameterEvent.stamp,
    Log.stamp of /rosout)."""
    from rclpy.serialization import serialize_message

    from redres_recorder.recorder import message_class

    assert RECORDED_TYPES[ROSOUT] == "rcl_interfaces/msg/Log"
    assert set(RECORDED_TYPES) == set(T.TOPIC_TYPES) | {ROSOUT}
    for topic, msgtype in RECORDED_TYPES.items():
        msg = message_class(msgtype)()
        stamp = msg.header.stamp if hasattr(msg, "header") else (
            msg.clock if hasattr(msg, "clock") else msg.stamp)
        stamp.sec, stamp.nanosec = 12, 345_678_901
        if hasattr(msg, "name"):
            msg.name = ["joint1"] if isinstance(msg.name, list) else "node"
        data = serialize_message(msg)
        assert stamp_ns(data) == 12_345_678_901, (topic, msgtype)
    with pytest.raises(ValueError):
        stamp_ns(b"\x01\x00\x00\x00" + bytes(8))
    assert stamp_ns(b"\x00\x00\x00\x00" + (7).to_bytes(4, "big") + (9).to_bytes(4, "big")) \
        == 7_000_000_009  # big-endian CDR


def _start_recorder(procs: Procs, env: dict[str, str], tmp, name: str = "rec",
                    expected: bool = False, extra: tuple[str, ...] = ()):
    bag = tmp / f"{name}_bag"
    custom = tmp / "custom.json"
    custom.write_text(json.dumps({T.META_SCENARIO: "tiny", T.META_SOURCE: "test"}))
    ready = tmp / f"{name}.ready"
    args = [PYTHON, "-m", "redres_recorder.recorder", "--out", str(bag), "--custom-data-file",
            str(custom), "--ready-file", str(ready), "--counts-file", str(tmp / f"{name}.counts")]
    if expected:
        args += ["--expected-file", str(tmp / f"{name}.expected")]
    child = procs.start(name, args + list(extra), env)
    wait_until(lambda: ready.exists() or child.poll() is not None, 30, "recorder ready")
    assert child.poll() is None, child.logs()
    return child, bag


def test_records_tiny_graph(tmp_path):
    with domain() as dom, Procs(tmp_path) as procs:
        env = ros_env(dom)
        rec, bag = _start_recorder(procs, env, tmp_path, expected=True)
        (tmp_path / "rec.expected").write_text(json.dumps({t: N for t in T.STEP_TOPICS}))
        pub = procs.start("pub", python_child(PUBLISHER) + [str(N), "0"], env)
        wait_until(lambda: "published" in pub.stdout() or pub.poll() is not None, 60,
                   "publisher done")
        assert "published" in pub.stdout(), pub.logs()
        time.sleep(0.3)
        assert procs.stop(rec, signal.SIGINT, grace=10) == 0, rec.logs()
        report = rec.last_json()
        assert report == json.loads((tmp_path / "rec.counts").read_text())
    counts = report["counts"]
    for topic in T.STEP_TOPICS:
        assert counts[topic] == N, (topic, json.dumps(report))
    assert counts[T.PARAMETER_EVENTS] == 1 and report["skipped"][T.PARAMETER_EVENTS] == 1
    assert counts[T.DIAGNOSTICS] == 1 and report["restamped"][T.DIAGNOSTICS] == 1

    assert bagio.is_complete(bag)
    data = bagio.read_bag(bag)
    assert data.custom_data[T.META_SCENARIO] == "tiny"
    want_t = np.arange(N, dtype=np.int64) * 1_000_000
    assert np.array_equal(data.joint_states.t_ns, want_t)
    assert np.array_equal(data.joint_states.position[:, 0], np.arange(N, dtype=float))
    assert np.array_equal(data.torque.position[:, 0], 100.0 + np.arange(N))
    assert np.array_equal(data.reference.rd[:, 0], np.arange(N, dtype=float))
    assert data.controller_state.fields == ["a", "b", "c"]
    assert data.parameter_events == [(N // 2 * 1_000_000, "/tiny_graph", {"k": 1.5})]
    assert data.start_ns == 0 and data.end_ns == (N - 1) * 1_000_000

    # rosbags AnyReader: log time == stamp for every message (the wall-stamped diagnostics
    # message is logged at the last /clock seen)
    from rosbags.highlevel import AnyReader

    with AnyReader([bag]) as reader:
        assert {c.topic for c in reader.connections} == set(RECORDED_TYPES)
        n = 0
        for conn, t_log, raw in reader.messages():
            if conn.topic == T.DIAGNOSTICS:
                assert t_log <= (N - 1) * 1_000_000
            else:
                assert t_log == stamp_ns(raw), conn.topic
            n += 1
        assert n == 5 * N + 2

    # mcap with the ROS 2 decoder
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    with open(bag / f"{bag.name}_0.mcap", "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        clocks = [(m.log_time, d.clock.sec * 10**9 + d.clock.nanosec)
                  for _, _, m, d in reader.iter_decoded_messages(topics=[T.CLOCK])]
    assert [a for a, _ in clocks] == [b for _, b in clocks] == want_t.tolist()


def test_waits_for_expected_counts(tmp_path):
    """SIGINT while messages are still coming: the recorder keeps them all (expected file)."""
    with domain() as dom, Procs(tmp_path) as procs:
        env = ros_env(dom)
        rec, bag = _start_recorder(procs, env, tmp_path, expected=True)
        (tmp_path / "rec.expected").write_text(json.dumps({t: N for t in T.STEP_TOPICS}))
        pub = procs.start("pub", python_child(PUBLISHER) + [str(N), "0.004"], env)
        # as soon as the first messages are in (bag grows), interrupt the recorder
        mcap = bag / f"{bag.name}_0.mcap"
        size0 = mcap.stat().st_size
        wait_until(lambda: mcap.stat().st_size > size0 or pub.poll() is not None, 60,
                   "first flush")
        t0 = time.monotonic()
        rec.signal(signal.SIGINT)
        assert rec.wait(15) == 0, rec.logs()
        assert time.monotonic() - t0 < 5.0
        assert "published" in pub.stdout() or pub.poll() is None, pub.logs()
    report = rec.last_json()
    assert all(report["counts"][t] == N for t in T.STEP_TOPICS), report
    assert bagio.is_complete(bag)


def test_sigkill_keeps_flushed_data(tmp_path):
    """SIGKILL after an idle second: the periodic flush had written everything; the bag is
    incomplete (no footer) and `repair_bag` recovers every message."""
    with domain() as dom, Procs(tmp_path) as procs:
        env = ros_env(dom)
        rec, bag = _start_recorder(procs, env, tmp_path)
        pub = procs.start("pub", python_child(PUBLISHER) + [str(N), "0", "3"], env)
        wait_until(lambda: "published" in pub.stdout() or pub.poll() is not None, 60,
                   "publisher done")
        # until the MCAP file has not grown for 1.2 s (> the 0.5 s flush period)
        mcap = bag / f"{bag.name}_0.mcap"
        sizes = [(time.monotonic(), mcap.stat().st_size)]

        def settled() -> bool:
            size = mcap.stat().st_size
            if size != sizes[-1][1]:
                sizes.append((time.monotonic(), size))
            return time.monotonic() - sizes[-1][0] > 1.2
        wait_until(settled, 30, "recorder idle")
        rec.signal(signal.SIGKILL)
        rec.wait(10)
    assert not bagio.is_complete(bag)
    with pytest.raises(bagio.BagFormatError, match="incomplete"):
        bagio.read_bag(bag)
    report = bagio.repair_bag(bag)
    for topic in T.STEP_TOPICS:
        assert report.recovered[topic] == N, report
    assert bagio.read_bag(bag).counts[T.CLOCK] == N


def test_recorder_in_process(tmp_path):
    """`Recorder` is importable and usable in-process (own context, `Recorder.spin_once`)."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rosgraph_msgs.msg import Clock

    from redres_recorder.recorder import Recorder

    with domain() as dom:
        ctx = rclpy.Context()
        rclpy.init(context=ctx, domain_id=dom)
        try:
            rec = Recorder(tmp_path / "bag", {"redres.scenario": "inproc"}, context=ctx,
                           topic_types={T.CLOCK: T.TOPIC_TYPES[T.CLOCK]})
            from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

            node = Node("inproc_pub", context=ctx)
            pub = node.create_publisher(Clock, T.CLOCK, QoSProfile(
                history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE,
                durability=DurabilityPolicy.TRANSIENT_LOCAL))
            ex = SingleThreadedExecutor(context=ctx)   # the publisher's; the recorder spins itself
            ex.add_node(node)
            wait_until(lambda: pub.get_subscription_count() >= 1, 10, "match")
            for i in range(20):
                msg = Clock()
                msg.clock.nanosec = i * 1000
                pub.publish(msg)
            deadline = time.monotonic() + 10
            while rec.counts[T.CLOCK] < 20 and time.monotonic() < deadline:
                rec.spin_once(0.05)
            ex.shutdown()
            node.destroy_node()
            rec.close()
        finally:
            rclpy.shutdown(context=ctx)
    assert rec.counts[T.CLOCK] == 20
    assert bagio.is_complete(tmp_path / "bag")


def test_keeps_only_the_launch_processes(tmp_path):
    """Two processes run the same publisher node ``tiny_graph`` (same name, same topics);
    the members file names only the first's pid: the bag holds exactly the first's
    messages (its /joint_states offset is 0, the other's 1000), the second's are dropped
    and counted, per topic and in the bag's custom_data (metadata.yaml and MCAP record).
    The members file is written after the recorder started (as the launcher does)."""
    members = tmp_path / "members.json"
    with domain() as dom, Procs(tmp_path) as procs:
        env = ros_env(dom)
        rec, bag = _start_recorder(procs, env, tmp_path, expected=True,
                                   extra=("--members-file", str(members)))
        (tmp_path / "rec.expected").write_text(json.dumps({t: N for t in T.STEP_TOPICS}))
        own = procs.start("own", python_child(PUBLISHER) + [str(N), "0", "30", "0"], env)
        members.write_text(json.dumps({"nodes": {"tiny_graph": own.pid}}))
        other = procs.start("other", python_child(PUBLISHER) + [str(N), "0", "30", "1000"],
                            env)
        for pub in (own, other):
            wait_until(lambda p=pub: "published" in p.stdout() or p.poll() is not None, 90,
                       "publisher done")
            assert "published" in pub.stdout(), pub.logs()
        assert procs.stop(rec, signal.SIGINT, grace=15) == 0, rec.logs()
        report = rec.last_json()
    assert report["identity_checked"] is True and report["pending"] == 0, report
    for topic in T.STEP_TOPICS:
        assert report["counts"][topic] == N and report["foreign"][topic] == N, report
    # the other's parameter change and diagnostics are foreign; its declaration is not
    assert report["foreign"][T.PARAMETER_EVENTS] == 1, report
    assert report["foreign"][T.DIAGNOSTICS] == 1, report
    assert report["foreign_total"] == 5 * N + 2
    assert report["counts"][T.PARAMETER_EVENTS] == 1 and report["counts"][T.DIAGNOSTICS] == 1
    assert list(report["foreign_sources"]) == [f"/tiny_graph (pid % 65536 = "
                                               f"{other.pid & 0xFFFF})"], report
    data = bagio.read_bag(bag)
    assert np.array_equal(data.joint_states.position[:, 0], np.arange(N, dtype=float))
    assert data.custom_data[T.META_FOREIGN] == str(5 * N + 2)
    from mcap.reader import make_reader

    with open(bag / f"{bag.name}_0.mcap", "rb") as fh:
        records = [m.metadata for m in make_reader(fh).iter_metadata() if m.name == "redres"]
    assert records[-1][T.META_FOREIGN] == str(5 * N + 2)
    assert records[-1][T.META_SCENARIO] == "tiny"


def test_identity_and_start_on_clock_in_process(tmp_path):
    """In one process (one pid): the member node's messages are kept, another node's are
    dropped (the graph's node name decides); the Fast DDS GID carries the pid; with
    ``start_on_clock`` the bag appears at the first member /clock, holding what came
    before it, and a recorder that never sees one leaves no bag."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from rclpy.node import Node
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock

    from redres_recorder.recorder import Recorder, gid_pid16

    members = tmp_path / "members.json"
    members.write_text(json.dumps({"nodes": {"inproc_member": os.getpid()}}))
    topics = {t: T.TOPIC_TYPES[t] for t in (T.CLOCK, T.DIAGNOSTICS)}
    qos = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)

    def diag(i: int) -> DiagnosticArray:
        d = DiagnosticArray()
        d.header.stamp.nanosec = i
        d.status = [DiagnosticStatus(name="inproc", message="ok", hardware_id="test")]
        return d

    with domain() as dom:
        ctx = rclpy.Context()
        rclpy.init(context=ctx, domain_id=dom)
        try:
            rec = Recorder(tmp_path / "bag", {T.META_SCENARIO: "inproc"}, context=ctx,
                           topic_types=topics, members_file=members, start_on_clock=True)
            idle = Recorder(tmp_path / "idle_bag", {T.META_SCENARIO: "idle"}, context=ctx,
                            topic_types=topics, members_file=members, start_on_clock=True,
                            node_name="idle_recorder")
            member = Node("inproc_member", context=ctx)
            other = Node("inproc_other", context=ctx)
            pubs = {(n.get_name(), t): n.create_publisher(c, t, qos)
                    for n in (member, other) for t, c in ((T.CLOCK, Clock),
                                                          (T.DIAGNOSTICS, DiagnosticArray))}
            gids = [bytes(i.endpoint_gid) for i in
                    rec.node.get_publishers_info_by_topic(T.CLOCK)]
            assert len(gids) == 2 and {gid_pid16(g) for g in gids} == {os.getpid() & 0xFFFF}
            wait_until(lambda: all(p.get_subscription_count() >= 2 for p in pubs.values()),
                       30, "matched")

            def spin_until(cond, what):
                def step():
                    rec.spin_once(0.02)
                    if idle.node is not None:
                        idle.spin_once(0.0)
                    return cond()
                wait_until(step, 30, what, period=0)

            pubs[("inproc_member", T.DIAGNOSTICS)].publish(diag(1))
            pubs[("inproc_other", T.DIAGNOSTICS)].publish(diag(2))
            spin_until(lambda: rec.received[T.DIAGNOSTICS] == 2
                       and idle.received[T.DIAGNOSTICS] == 2, "diagnostics")
            assert not (tmp_path / "bag").exists()          # no /clock yet: no bag
            assert rec.foreign == {T.DIAGNOSTICS: 1} and rec.accepted()[T.DIAGNOSTICS] == 1
            idle.close()                                    # never saw a /clock
            other_clock = Clock()
            other_clock.clock.nanosec = 3
            pubs[("inproc_other", T.CLOCK)].publish(other_clock)   # foreign: no bag either
            spin_until(lambda: rec.received[T.CLOCK] == 1, "foreign clock")
            assert not (tmp_path / "bag").exists()
            clock = Clock()
            clock.clock.nanosec = 5
            pubs[("inproc_member", T.CLOCK)].publish(clock)
            spin_until(lambda: rec.counts.get(T.CLOCK) == 1, "member clock")
            assert (tmp_path / "bag").exists() and rec.counts[T.DIAGNOSTICS] == 1
            for n in (member, other):
                n.destroy_node()
            rec.close()
        finally:
            rclpy.shutdown(context=ctx)
    assert rec.foreign == {T.DIAGNOSTICS: 1, T.CLOCK: 1}
    data = bagio.read_bag(tmp_path / "bag")
    assert data.counts[T.CLOCK] == 1 and data.counts[T.DIAGNOSTICS] == 1
    assert data.custom_data[T.META_FOREIGN] == "2"
    assert not (tmp_path / "idle_bag").exists()
    assert idle.report()["bag"] is None
    assert idle.report()["held_discarded"] == {T.DIAGNOSTICS: 1}
    assert idle.report()["foreign"] == {T.DIAGNOSTICS: 1}
