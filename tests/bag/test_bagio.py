"""Bag I/O (redres_bag): round trips, both readers, crash repair, errors, speed.

Every expected value is computed here from the step index (closed-form functions below), not
taken from the module's output; decoded values are compared exactly (float64 survives CDR).
The crash tests cut or kill real bags and check the recovered messages against an oracle
built with the ``mcap`` library's own chunk index, independent of ``repair_bag``'s scanner.
No ROS graph is needed; rclpy is only used for its serializer.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

try:  # the test venv installs the packages; fall back to the source tree
    import redres_bag
except ImportError:  # pragma: no cover
    _SRC = Path(__file__).resolve().parents[2] / "ros_ws" / "src"
    sys.path[:0] = [str(_SRC / "redres_bag"), str(_SRC / "redres_core")]
    import redres_bag
from mcap.data_stream import ReadDataStream
from mcap.reader import make_reader
from mcap.records import Chunk, Message
from mcap.stream_reader import breakup_chunk
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader

from redres_bag import cdr
from redres_core import topics as T

LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
DT_NS = 1_000_000  # 1 kHz
NAMES = ["joint1", "joint2", "joint3"]
FIELDS = list(T.CONTROLLER_STATE_FIELDS)
CUSTOM = {
    T.META_PARAMS: "/**:\n  ros__parameters:\n    k: 2.0\n    damping: true\n",
    T.META_SCENARIO: "linear",
    T.META_SOURCE: "sim",
    T.META_VERSION: "0.1.0",
}
SRC_PATHS = [str(Path(redres_bag.__file__).resolve().parents[1]),
             str(Path(T.__file__).resolve().parents[1])]


# ---- closed-form expected content of a run ---------------------------------------------

def q_of(i: int) -> np.ndarray:
    return np.array([1e-3 * i, -2e-3 * i, 0.5 + 1e-4 * i])


def v_of(i: int) -> np.ndarray:
    return np.array([0.1 + i, 0.2 * i, -0.3 - i / 7])


def tau_of(i: int) -> np.ndarray:
    return np.array([1.0 + i, -2.0 - i / 3, 0.25 * i])


def applied_of(i: int) -> np.ndarray:
    return np.zeros(3) if i == 0 else tau_of(i - 1)


def cs_of(i: int) -> np.ndarray:
    return np.arange(11.0) * 0.5 + i / 9


def ref_of(i: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, float]:
    return (np.array([0.3 + 1e-3 * i, 0.1 - i / 11]), np.array([1e-3, -i * 1e-3]),
            np.array([i / 13, 2.0]), i / 100, 0.01 + i / 1e5)


def params_of(i: int) -> dict[str, redres_bag.ParameterValueT]:
    return {"k": 1.0 + i, "damping": i % 2 == 0, "iters": 3 * i - 7, "pinv": f"m{i}"}


def diag_of(i: int) -> list[tuple[int, str, str, dict[str, str]]]:
    return [(0, "redres_controller", "ok", {"drops": str(i), "k": "2.0"}),
            (1, "redres_sim", f"late {i}", {})]


PARAM_EVERY = 50
DIAG_EVERY = 100


def write_run(path: Path, n: int, **kwargs: object) -> dict[str, int]:
    """Write ``n`` 1 kHz steps of all seven topics with the helpers; returns counts."""
    with redres_bag.BagWriter(path, custom_data=CUSTOM, **kwargs) as w:  # type: ignore[arg-type]
        for topic, typ in T.TOPIC_TYPES.items():
            w.add_topic(topic, typ)
        write_steps(w, range(n))
        return w.counts


def write_steps(w: redres_bag.BagWriter, steps: range) -> None:
    for i in steps:
        t = i * DT_NS
        w.write(T.CLOCK, t, redres_bag.clock(t))
        w.write(T.JOINT_STATES, t,
                redres_bag.joint_state(t, NAMES, q_of(i), v_of(i), applied_of(i)))
        w.write(T.REFERENCE, t, redres_bag.reference(t, *ref_of(i)))
        w.write(T.TORQUE, t, redres_bag.joint_state(t, NAMES, q_of(i), v_of(i), tau_of(i)))
        w.write(T.CONTROLLER_STATE, t,
                redres_bag.joint_state(t, FIELDS, cs_of(i), np.zeros(11), np.zeros(11)))
        if i % PARAM_EVERY == 0:
            w.write(T.PARAMETER_EVENTS, t, redres_bag.parameter_event(t, "/redres_controller",
                                                                 params_of(i)))
        if i % DIAG_EVERY == 0:
            w.write(T.DIAGNOSTICS, t, redres_bag.diagnostic_array(t, diag_of(i)))


def expected_counts(n: int) -> dict[str, int]:
    c = {t: n for t in T.STEP_TOPICS}
    c[T.PARAMETER_EVENTS] = len(range(0, n, PARAM_EVERY))
    c[T.DIAGNOSTICS] = len(range(0, n, DIAG_EVERY))
    return c


def check_step_prefix(data: redres_bag.BagData, counts: dict[str, int]) -> None:
    """The decoded step topics equal the closed-form values of their first counts[topic] steps."""
    k = counts.get(T.JOINT_STATES, 0)
    js = data.joint_states
    assert len(js) == k
    if k:
        assert js.names == NAMES
        np.testing.assert_array_equal(js.t_ns, np.arange(k) * DT_NS)
        np.testing.assert_array_equal(js.t, np.arange(k) * DT_NS * 1e-9)
        np.testing.assert_array_equal(js.position, [q_of(i) for i in range(k)])
        np.testing.assert_array_equal(js.velocity, [v_of(i) for i in range(k)])
        np.testing.assert_array_equal(js.effort, [applied_of(i) for i in range(k)])
    k = counts.get(T.TORQUE, 0)
    assert len(data.torque) == k
    if k:
        np.testing.assert_array_equal(data.torque.effort, [tau_of(i) for i in range(k)])
        np.testing.assert_array_equal(data.torque.position, [q_of(i) for i in range(k)])
    k = counts.get(T.REFERENCE, 0)
    ref = data.reference
    assert len(ref) == k
    if k:
        np.testing.assert_array_equal(ref.t_ns, np.arange(k) * DT_NS)
        for j, name in enumerate(("rd", "rd_dot", "rd_ddot")):
            np.testing.assert_array_equal(getattr(ref, name), [ref_of(i)[j] for i in range(k)])
        np.testing.assert_array_equal(ref.s, [ref_of(i)[3] for i in range(k)])
        np.testing.assert_array_equal(ref.sdot, [ref_of(i)[4] for i in range(k)])
    k = counts.get(T.CONTROLLER_STATE, 0)
    cs = data.controller_state
    assert len(cs) == k
    if k:
        assert cs.fields == FIELDS
        np.testing.assert_array_equal(cs.values, [cs_of(i) for i in range(k)])
        np.testing.assert_array_equal(cs.column("task_error"), [cs_of(i)[2] for i in range(k)])
    k = counts.get(T.PARAMETER_EVENTS, 0)
    assert data.parameter_events == [
        (i * DT_NS, "/redres_controller", params_of(i)) for i in range(0, k * PARAM_EVERY,
                                                                       PARAM_EVERY)]
    for _, _, changed in data.parameter_events:  # types survive, bool is not int
        assert [type(v) for v in changed.values()] == [float, bool, int, str]
    k = counts.get(T.DIAGNOSTICS, 0)
    want = [redres_bag.DiagnosticRecord(i * DT_NS, lvl, name, msg, "", vals)
            for i in range(0, k * DIAG_EVERY, DIAG_EVERY) for lvl, name, msg, vals in diag_of(i)]
    assert data.diagnostics == want


def mcap_file(bag: Path) -> Path:
    """The bag's MCAP file (named after the directory it was recorded in)."""
    [found] = bag.glob("*.mcap")
    return found


def mcap_counts(bag: Path) -> dict[str, int]:
    """Messages per topic counted by iterating the bag with the mcap library."""
    out: dict[str, int] = {}
    with open(mcap_file(bag), "rb") as fh:
        for _, channel, _ in make_reader(fh).iter_messages():
            out[channel.topic] = out.get(channel.topic, 0) + 1
    return out


def anyreader_counts(bag: Path) -> dict[str, int]:
    """Messages per topic counted by iterating the bag with rosbags' AnyReader."""
    out: dict[str, int] = {}
    with AnyReader([bag]) as reader:
        for conn, _, _ in reader.messages():
            out[conn.topic] = out.get(conn.topic, 0) + 1
    return out


def metadata(bag: Path) -> dict:
    text = (bag / "metadata.yaml").read_text()
    return yaml.load(text, Loader=LOADER)["rosbag2_bagfile_information"]


def metadata_counts(bag: Path) -> dict[str, int]:
    return {t["topic_metadata"]["name"]: t["message_count"]
            for t in metadata(bag)["topics_with_message_count"]}


def ros_type_hash(msgtype: str) -> str | None:
    """RIHS01 hash of ``msgtype`` from the ROS installation's type description JSON."""
    prefixes = [Path(sys.prefix)] + [Path(p) for p in
                                     os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    for prefix in prefixes:
        f = prefix / "share" / f"{msgtype}.json"
        if f.is_file():
            d = json.loads(f.read_text())
            return next(h["hash_string"] for h in d["type_hashes"] if h["type_name"] == msgtype)
    return None


# ---- round trips ------------------------------------------------------------------------

N_SMALL = 250


@pytest.fixture(scope="module")
def small_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    bag = tmp_path_factory.mktemp("bags") / "20260101-000000_linear"
    counts = write_run(bag, N_SMALL, chunk_size=4096)
    assert counts == expected_counts(N_SMALL)
    return bag


def test_read_messages_raw_in_log_time_order(small_bag: Path, tmp_path: Path) -> None:
    """The player's reader: raw CDR in log-time order, file order within one time."""
    got = redres_bag.read_messages(mcap_file(small_bag))
    assert got.path == small_bag
    assert [topic for _, topic, _ in got.messages] == [t for t, _ in record_sizes(N_SMALL)]
    assert got.topics == {t: (typ, redres_bag.REDRES_QOS_PROFILES)
                          for t, typ in T.TOPIC_TYPES.items()}
    assert got.counts() == expected_counts(N_SMALL)
    with AnyReader([small_bag]) as reader:  # the same bytes as an independent reader's
        for conn in reader.connections:
            want = [(t, bytes(d)) for _, t, d in reader.messages(connections=[conn])]
            assert [(t, d) for t, topic, d in got.messages if topic == conn.topic] == want
    bag = tmp_path / "unordered"
    with redres_bag.BagWriter(bag, custom_data={}) as w:
        for topic in (T.CLOCK, T.TORQUE):
            w.add_topic(topic, T.TOPIC_TYPES[topic])
        for t, topic in [(5, T.CLOCK), (3, T.TORQUE), (3, T.CLOCK), (1, T.TORQUE)]:
            msg = (redres_bag.clock(t) if topic == T.CLOCK else
                   redres_bag.joint_state(t, NAMES, q_of(t), v_of(t), tau_of(t)))
            w.write(topic, t, msg)
    got = redres_bag.read_messages(bag)
    assert [(t, topic) for t, topic, _ in got.messages] == [
        (1, T.TORQUE), (3, T.TORQUE), (3, T.CLOCK), (5, T.CLOCK)]
    assert (got.start_ns, got.end_ns) == (1, 5)
    (bag / "metadata.yaml").write_text("rosbag2_bagfile_information: {message_count: 3}\n")
    with pytest.raises(redres_bag.BagFormatError, match="not a complete bag.*repair"):
        redres_bag.read_messages(bag)


def test_read_bag_round_trip(small_bag: Path) -> None:
    data = redres_bag.read_bag(small_bag)
    assert data.custom_data == CUSTOM
    assert data.topics == T.TOPIC_TYPES
    assert data.counts == expected_counts(N_SMALL)
    assert (data.start_ns, data.end_ns) == (0, (N_SMALL - 1) * DT_NS)
    assert data.warnings == []
    check_step_prefix(data, expected_counts(N_SMALL))
    # the MCAP file itself is accepted too
    assert redres_bag.read_bag(mcap_file(small_bag)).counts == data.counts
    assert redres_bag.is_complete(small_bag)


def test_anyreader_opens_and_decodes(small_bag: Path) -> None:
    with AnyReader([small_bag]) as reader:
        assert {c.topic: c.msgtype for c in reader.connections} == T.TOPIC_TYPES
        assert {c.topic: c.msgcount for c in reader.connections} == expected_counts(N_SMALL)
        js = [reader.deserialize(d, c.msgtype) for c, _, d in reader.messages()
              if c.topic == T.JOINT_STATES]
        torque_times = [t for c, t, _ in reader.messages() if c.topic == T.TORQUE]
    assert len(js) == N_SMALL
    np.testing.assert_array_equal([m.position for m in js], [q_of(i) for i in range(N_SMALL)])
    assert [m.name for m in js] == [NAMES] * N_SMALL
    assert torque_times == [i * DT_NS for i in range(N_SMALL)]  # log time = sim time


def test_mcap_ros2_reader_opens_and_decodes(small_bag: Path) -> None:
    with open(mcap_file(small_bag), "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        assert (header.profile, header.library) == ("ros2", "redres")
        assert {m.name: m.metadata for m in reader.iter_metadata()}["redres"] == CUSTOM
        summary = reader.get_summary()
        assert summary is not None
        for ch in summary.channels.values():
            schema = summary.schemas[ch.schema_id]
            assert (ch.message_encoding, schema.encoding) == ("cdr", "ros2msg")
            assert schema.name == T.TOPIC_TYPES[ch.topic]
            assert ch.metadata["offered_qos_profiles"] == redres_bag.REDRES_QOS_PROFILES
            assert ch.metadata["topic_type_hash"].startswith("RIHS01_")
        got: dict[str, list] = {}
        for _, ch, msg, dec in reader.iter_decoded_messages():
            got.setdefault(ch.topic, []).append((msg.log_time, dec))
    assert {k: len(v) for k, v in got.items()} == expected_counts(N_SMALL)
    for i, (t, m) in enumerate(got[T.REFERENCE]):
        rd, rd_dot, rd_ddot, s, sdot = ref_of(i)
        assert t == i * DT_NS
        assert list(m.joint_names) == ["x", "y"] and len(m.points) == 1
        p = m.points[0]
        assert list(p.positions) == list(rd) and list(p.velocities) == list(rd_dot)
        assert list(p.accelerations) == list(rd_ddot) and list(p.effort) == [s, sdot]
        assert (p.time_from_start.sec * 10**9 + p.time_from_start.nanosec) == t
    for i, (_, m) in enumerate(got[T.CLOCK]):
        assert m.clock.sec * 10**9 + m.clock.nanosec == i * DT_NS
    for j, (_, m) in enumerate(got[T.PARAMETER_EVENTS]):
        i = j * PARAM_EVERY
        assert m.node == "/redres_controller" and not m.new_parameters
        vals = {p.name: (p.value.type, p.value) for p in m.changed_parameters}
        assert vals["k"][0] == 3 and vals["k"][1].double_value == 1.0 + i
        assert vals["damping"][0] == 1 and vals["damping"][1].bool_value == (i % 2 == 0)
        assert vals["iters"][0] == 2 and vals["iters"][1].integer_value == 3 * i - 7
        assert vals["pinv"][0] == 4 and vals["pinv"][1].string_value == f"m{i}"
    for j, (_, m) in enumerate(got[T.DIAGNOSTICS]):
        i = j * DIAG_EVERY
        assert [(s.level, s.name, s.message, {kv.key: kv.value for kv in s.values})
                for s in m.status] == [(lvl, n, msg, v) for lvl, n, msg, v in diag_of(i)]


def test_rclpy_can_deserialize_our_bytes(small_bag: Path) -> None:
    ser = pytest.importorskip("rclpy.serialization")
    from rcl_interfaces.msg import ParameterEvent
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory

    classes = {T.JOINT_STATES: JointState, T.REFERENCE: JointTrajectory,
               T.PARAMETER_EVENTS: ParameterEvent}
    seen = {k: 0 for k in classes}
    with open(mcap_file(small_bag), "rb") as fh:
        for _, ch, msg in make_reader(fh).iter_messages(topics=list(classes)):
            m = ser.deserialize_message(msg.data, classes[ch.topic])
            i = msg.log_time // DT_NS
            if ch.topic == T.JOINT_STATES:
                assert list(m.name) == NAMES
                assert list(m.position) == list(q_of(i)) and list(m.effort) == list(applied_of(i))
            elif ch.topic == T.REFERENCE:
                assert list(m.points[0].effort) == [ref_of(i)[3], ref_of(i)[4]]
            else:
                got = {p.name: p.value for p in m.changed_parameters}
                assert got["damping"].type == 1 and got["damping"].bool_value == (i % 2 == 0)
                assert list(got["k"].byte_array_value) == []
            seen[ch.topic] += 1
    assert seen == {T.JOINT_STATES: N_SMALL, T.REFERENCE: N_SMALL,
                    T.PARAMETER_EVENTS: expected_counts(N_SMALL)[T.PARAMETER_EVENTS]}


def test_metadata_yaml_is_rosbag2_v9(small_bag: Path) -> None:
    md = metadata(small_bag)
    name = mcap_file(small_bag).name
    assert md["version"] == 9 and md["storage_identifier"] == "mcap"
    assert md["ros_distro"] == "jazzy"
    assert md["compression_format"] == "" and md["compression_mode"] == ""
    assert md["relative_file_paths"] == [name]
    assert md["custom_data"] == CUSTOM
    total = sum(expected_counts(N_SMALL).values())
    assert md["message_count"] == total
    assert md["starting_time"] == {"nanoseconds_since_epoch": 0}
    assert md["duration"] == {"nanoseconds": (N_SMALL - 1) * DT_NS}
    assert md["files"] == [{"path": name, "starting_time": {"nanoseconds_since_epoch": 0},
                            "duration": {"nanoseconds": (N_SMALL - 1) * DT_NS},
                            "message_count": total}]
    assert metadata_counts(small_bag) == expected_counts(N_SMALL)
    for entry in md["topics_with_message_count"]:
        tm = entry["topic_metadata"]
        assert tm["type"] == T.TOPIC_TYPES[tm["name"]]
        assert tm["serialization_format"] == "cdr"
        [qos] = tm["offered_qos_profiles"]
        assert (qos["reliability"], qos["history"], qos["durability"]) == (
            "reliable", "keep_all", "transient_local")
        want = ros_type_hash(tm["type"]) or redres_bag.typestore().hash_rihs01(tm["type"])
        assert tm["type_description_hash"] == want
    # the same summary is embedded as the rosbag2 MCAP metadata record
    with open(mcap_file(small_bag), "rb") as fh:
        records = {m.name: m.metadata for m in make_reader(fh).iter_metadata()}
    embedded = yaml.safe_load(records["rosbag2"]["serialized_metadata"])
    assert embedded == md


def test_type_hashes_match_ros() -> None:
    if ros_type_hash("sensor_msgs/msg/JointState") is None:
        pytest.skip("no ROS type description JSON files found")
    for msgtype in set(T.TOPIC_TYPES.values()):
        assert redres_bag.typestore().hash_rihs01(msgtype) == ros_type_hash(msgtype)


def test_zstd_chunks_round_trip(tmp_path: Path) -> None:
    bag = tmp_path / "z"
    write_run(bag, 120, compression="zstd", chunk_size=8192)
    data = redres_bag.read_bag(bag)
    check_step_prefix(data, expected_counts(120))
    assert mcap_counts(bag) == anyreader_counts(bag) == expected_counts(120)


# ---- raw bytes from rclpy ---------------------------------------------------------------

def test_rclpy_raw_bytes_round_trip(tmp_path: Path) -> None:
    ser = pytest.importorskip("rclpy.serialization")
    from builtin_interfaces.msg import Duration, Time
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from rcl_interfaces.msg import Parameter, ParameterEvent, ParameterType, ParameterValue
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    def stamp(t: int) -> Time:
        return Time(sec=t // 10**9, nanosec=t % 10**9)

    n = 300
    bag = tmp_path / "rclpy"
    with redres_bag.BagWriter(bag, custom_data=CUSTOM, chunk_size=2048) as w:
        for topic, typ in T.TOPIC_TYPES.items():
            w.add_topic(topic, typ)
        for i in range(n):
            t = 1_700_000_000 * 10**9 + i * DT_NS  # nanosec wraps into sec
            w.write_raw(T.CLOCK, t, ser.serialize_message(Clock(clock=stamp(t))))
            js = JointState(name=NAMES, position=q_of(i).tolist(), velocity=v_of(i).tolist(),
                            effort=applied_of(i).tolist())
            js.header.stamp = stamp(t)
            w.write_raw(T.JOINT_STATES, t, ser.serialize_message(js))
            rd, rd_dot, rd_ddot, s, sdot = ref_of(i)
            jt = JointTrajectory(joint_names=["x", "y"], points=[JointTrajectoryPoint(
                positions=rd.tolist(), velocities=rd_dot.tolist(), accelerations=rd_ddot.tolist(),
                effort=[s, sdot], time_from_start=Duration(sec=t // 10**9, nanosec=t % 10**9))])
            jt.header.stamp = stamp(t)
            w.write_raw(T.REFERENCE, t, ser.serialize_message(jt))
            cs = JointState(name=FIELDS, position=cs_of(i).tolist(), velocity=[0.0] * 11,
                            effort=[0.0] * 11)
            cs.header.stamp = stamp(t)
            w.write_raw(T.CONTROLLER_STATE, t, ser.serialize_message(cs))
            if i % 100 == 0:  # rclpy puts trailing bytes after the empty sequences here
                ev = ParameterEvent(node="/redres_traj", stamp=stamp(t), changed_parameters=[
                    Parameter(name="k", value=ParameterValue(
                        type=ParameterType.PARAMETER_DOUBLE, double_value=0.5 * i)),
                    Parameter(name="gravity", value=ParameterValue(
                        type=ParameterType.PARAMETER_BOOL, bool_value=True)),
                    Parameter(name="path", value=ParameterValue(
                        type=ParameterType.PARAMETER_STRING, string_value="circle"))])
                w.write_raw(T.PARAMETER_EVENTS, t, ser.serialize_message(ev))
                da = DiagnosticArray(status=[DiagnosticStatus(
                    level=DiagnosticStatus.WARN, name="sim", message="m", hardware_id="hw",
                    values=[KeyValue(key="drops", value=str(i))])])
                da.header.stamp = stamp(t)
                w.write_raw(T.DIAGNOSTICS, t, ser.serialize_message(da))
    t0 = 1_700_000_000 * 10**9
    data = redres_bag.read_bag(bag)
    assert data.warnings == []
    np.testing.assert_array_equal(data.joint_states.t_ns, t0 + np.arange(n) * DT_NS)
    np.testing.assert_array_equal(data.joint_states.position, [q_of(i) for i in range(n)])
    np.testing.assert_array_equal(data.joint_states.effort, [applied_of(i) for i in range(n)])
    np.testing.assert_array_equal(data.reference.rd_ddot, [ref_of(i)[2] for i in range(n)])
    np.testing.assert_array_equal(data.reference.sdot, [ref_of(i)[4] for i in range(n)])
    np.testing.assert_array_equal(data.controller_state.values, [cs_of(i) for i in range(n)])
    assert data.parameter_events == [
        (t0 + i * DT_NS, "/redres_traj", {"k": 0.5 * i, "gravity": True, "path": "circle"})
        for i in range(0, n, 100)]
    assert [d.values for d in data.diagnostics] == [{"drops": str(i)} for i in range(0, n, 100)]
    assert all(d.level == 1 and d.hardware_id == "hw" for d in data.diagnostics)
    # the vectorized path handled rclpy's layout (garbage padding) for every message
    with AnyReader([bag]) as reader:
        raws = [d for c, _, d in reader.messages() if c.topic == T.JOINT_STATES]
    assert sum(len(idx) for idx, _, _ in cdr.batches(raws, cdr.JS_STEPS)) == n
    # both readers open it
    assert data.counts[T.TORQUE] == 0  # registered, never written
    written = {k: v for k, v in data.counts.items() if v}
    assert mcap_counts(bag) == anyreader_counts(bag) == written
    with open(mcap_file(bag), "rb") as fh:
        decoded = [(ch.topic, m) for _, ch, _, m in
                   make_reader(fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages()]
    evs = [m for topic, m in decoded if topic == T.PARAMETER_EVENTS]
    assert [m.changed_parameters[0].value.double_value for m in evs] == [0.5 * i for i in
                                                                         range(0, n, 100)]


# ---- decoding of odd layouts ----------------------------------------------------------

def test_fast_path_agrees_with_generic_decoder_on_mixed_layouts(tmp_path: Path) -> None:
    """Frame ids of several lengths, big-endian CDR, short arrays: values still exact."""
    ts = redres_bag.typestore()
    bag = tmp_path / "mixed"
    n = 120
    with redres_bag.BagWriter(bag, custom_data={}) as w:
        w.add_topic(T.JOINT_STATES, T.TOPIC_TYPES[T.JOINT_STATES])
        for i in range(n):
            t = i * DT_NS
            m = redres_bag.joint_state(t, NAMES, q_of(i), v_of(i), tau_of(i),
                                       frame_id="f" * (i % 5))
            if i % 17 == 3:
                m.effort = np.zeros(0)  # a short array -> NaN row + warning
            big = i % 10 == 7
            raw = ts.serialize_cdr(m, m.__msgtype__, little_endian=not big)
            w.write_raw(T.JOINT_STATES, t, raw)
    data = redres_bag.read_bag(bag)
    js = data.joint_states
    short = np.array([i % 17 == 3 for i in range(n)])
    np.testing.assert_array_equal(js.position, [q_of(i) for i in range(n)])
    np.testing.assert_array_equal(js.velocity, [v_of(i) for i in range(n)])
    np.testing.assert_array_equal(js.effort[~short], [tau_of(i) for i in range(n) if not short[i]])
    assert np.isnan(js.effort[short]).all()
    assert data.warnings == [f"/joint_states effort: {short.sum()} message(s) with an array "
                             "length other than 3 (NaN rows)"]
    np.testing.assert_array_equal(js.t_ns, np.arange(n) * DT_NS)


def test_changing_joint_names_are_an_error(tmp_path: Path) -> None:
    bag = tmp_path / "names"
    with redres_bag.BagWriter(bag, custom_data={}) as w:
        w.add_topic(T.TORQUE, T.TOPIC_TYPES[T.TORQUE])
        for i in range(10):
            names = NAMES if i != 6 else ["joint1", "joint3", "joint2"]
            w.write(T.TORQUE, i, redres_bag.joint_state(i, names, q_of(i), v_of(i), tau_of(i)))
    with pytest.raises(redres_bag.BagFormatError, match=r"/redres/torque: message 6 has names"):
        redres_bag.read_bag(bag)


def test_decode_cdr_accepts_rclpy_trailing_bytes() -> None:
    ser = pytest.importorskip("rclpy.serialization")
    from rcl_interfaces.msg import ParameterEvent

    raw = ser.serialize_message(ParameterEvent(node="/n"))
    msg = redres_bag.decode_cdr(raw, "rcl_interfaces/msg/ParameterEvent")
    assert msg.node == "/n" and list(msg.changed_parameters) == []
    with pytest.raises(ValueError, match="not CDR"):
        redres_bag.decode_cdr(b"\x07\x07\x00\x00", "rcl_interfaces/msg/ParameterEvent")
    with pytest.raises(ValueError, match="truncated"):
        redres_bag.decode_cdr(raw[:9], "rcl_interfaces/msg/ParameterEvent")


# ---- writer behaviour -------------------------------------------------------------------

def test_refuses_to_overwrite(tmp_path: Path, small_bag: Path) -> None:
    before = mcap_file(small_bag).read_bytes()
    with pytest.raises(redres_bag.BagExistsError) as err:
        redres_bag.BagWriter(small_bag, custom_data={})
    assert str(small_bag) in str(err.value) and err.value.path == small_bag
    assert mcap_file(small_bag).read_bytes() == before and redres_bag.is_complete(small_bag)
    empty = tmp_path / "empty_dir"
    empty.mkdir()
    with pytest.raises(redres_bag.BagExistsError, match="empty_dir"):
        redres_bag.BagWriter(empty, custom_data={})
    assert list(empty.iterdir()) == []
    afile = tmp_path / "a_file"
    afile.write_text("x")
    with pytest.raises(redres_bag.BagExistsError, match="a_file"):
        redres_bag.BagWriter(afile, custom_data={})
    assert afile.read_text() == "x"
    assert issubclass(redres_bag.BagExistsError, redres_bag.BagError)


def test_exception_inside_with_still_closes_cleanly(tmp_path: Path) -> None:
    bag = tmp_path / "boom"
    with pytest.raises(RuntimeError, match="controller died"):
        with redres_bag.BagWriter(bag, custom_data=CUSTOM, chunk_size=1024) as w:
            for topic, typ in T.TOPIC_TYPES.items():
                w.add_topic(topic, typ)
            write_steps(w, range(77))
            raise RuntimeError("controller died")
    assert w.closed
    assert redres_bag.is_complete(bag)
    data = redres_bag.read_bag(bag)
    assert data.counts == expected_counts(77) == metadata_counts(bag)
    check_step_prefix(data, data.counts)


def test_writer_misuse_raises_bag_errors(tmp_path: Path) -> None:
    with pytest.raises(redres_bag.BagWriteError, match="custom_data"):
        redres_bag.BagWriter(tmp_path / "c", custom_data={"n": 3})  # type: ignore[dict-item]
    w = redres_bag.BagWriter(tmp_path / "m", custom_data={})
    cid = w.add_topic(T.CLOCK, T.TOPIC_TYPES[T.CLOCK])
    assert w.add_topic(T.CLOCK, T.TOPIC_TYPES[T.CLOCK]) == cid
    with pytest.raises(redres_bag.BagWriteError, match="registered as"):
        w.add_topic(T.CLOCK, "std_msgs/msg/String")
    with pytest.raises(redres_bag.BagWriteError, match="unknown message type"):
        w.add_topic("/x", "nope_msgs/msg/Nope")
    with pytest.raises(redres_bag.BagWriteError, match="offered_qos_profiles"):
        w.add_topic("/y", "std_msgs/msg/String", qos_profiles="a: [")
    with pytest.raises(redres_bag.BagWriteError, match="was not added"):
        w.write(T.JOINT_STATES, 0, redres_bag.clock(0))
    with pytest.raises(redres_bag.BagWriteError, match="carries rosgraph_msgs/msg/Clock"):
        w.write(T.CLOCK, 0, redres_bag.joint_state(0, NAMES, q_of(0), v_of(0), tau_of(0)))
    with pytest.raises(redres_bag.BagWriteError, match="log time"):
        w.write(T.CLOCK, -1, redres_bag.clock(0))
    w.write(T.CLOCK, 5, redres_bag.clock(5))
    w.close()
    w.close()  # idempotent
    with pytest.raises(redres_bag.BagWriteError, match="closed"):
        w.write_raw(T.CLOCK, 6, b"\x00\x01\x00\x00" + bytes(8))
    assert redres_bag.read_bag(tmp_path / "m").counts == {T.CLOCK: 1}


def test_empty_qos_profiles_and_empty_bag(tmp_path: Path) -> None:
    bag = tmp_path / "noqos"
    with redres_bag.BagWriter(bag, custom_data={}) as w:
        w.add_topic(T.CLOCK, T.TOPIC_TYPES[T.CLOCK], qos_profiles="")
    assert metadata(bag)["topics_with_message_count"][0]["topic_metadata"][
        "offered_qos_profiles"] == []
    data = redres_bag.read_bag(bag)
    assert data.counts == {T.CLOCK: 0} and len(data.joint_states) == 0
    assert data.joint_states.position.shape == (0, 0) and data.reference.rd.shape == (0, 2)
    assert (data.start_ns, data.end_ns) == (0, 0)


def test_helpers_validate_and_fill_every_field() -> None:
    with pytest.raises(ValueError, match="velocity: expected 3 values, got 2"):
        redres_bag.joint_state(0, NAMES, [1, 2, 3], [1, 2], [1, 2, 3])
    with pytest.raises(ValueError, match="rd: expected 2"):
        redres_bag.reference(0, [1, 2, 3], [1, 2], [1, 2], 0.0, 0.0)
    with pytest.raises(ValueError, match="unsupported value type list"):
        redres_bag.parameter_event(0, "/n", {"x": [1, "a"]})  # type: ignore[list-item]
    with pytest.raises(ValueError, match="unsupported value type list"):
        redres_bag.parameter_event(0, "/n", {"x": [True, False]})
    arrays = redres_bag.parameter_event(0, "/n", {"kp": [300, 200.5], "s": ["a", "b"]})
    kp, names = (p.value for p in arrays.changed_parameters)
    assert kp.type == 8 and kp.double_array_value.tolist() == [300.0, 200.5]  # DOUBLE_ARRAY
    assert names.type == 9 and names.string_array_value == ["a", "b"]        # STRING_ARRAY
    m = redres_bag.joint_state(-1, NAMES, [1, 2, 3], [4, 5, 6], [7, 8, 9])
    assert (m.header.stamp.sec, m.header.stamp.nanosec) == (-1, 999_999_999)
    assert all(a.dtype == np.float64 for a in (m.position, m.velocity, m.effort))
    ev = redres_bag.parameter_event(0, "/n", {"b": np.bool_(True), "i": np.int32(4), "f": 1})
    types = [p.value.type for p in ev.changed_parameters]
    assert types == [1, 2, 2]
    v = ev.changed_parameters[0].value
    assert v.byte_array_value.dtype == np.uint8 and v.bool_array_value.dtype == np.bool_
    assert v.integer_array_value.dtype == np.int64 and v.double_array_value.dtype == np.float64


def test_thread_safety(tmp_path: Path) -> None:
    bag = tmp_path / "threads"
    n = 400
    with redres_bag.BagWriter(bag, custom_data={}, chunk_size=1500) as w:
        for topic in (T.JOINT_STATES, T.TORQUE, T.CLOCK):
            w.add_topic(topic, T.TOPIC_TYPES[topic])

        def worker(topic: str, offset: int) -> None:
            for i in range(offset, n, 2):
                t = i * DT_NS
                if topic == T.CLOCK:
                    w.write(topic, t, redres_bag.clock(t))
                else:
                    w.write(topic, t, redres_bag.joint_state(t, NAMES, q_of(i), v_of(i), tau_of(i)))

        threads = [threading.Thread(target=worker, args=(topic, off))
                   for topic in (T.JOINT_STATES, T.TORQUE, T.CLOCK) for off in (0, 1)]
        for th in threads:
            th.start()
        for th in threads:
            th.join()
    data = redres_bag.read_bag(bag)
    assert data.counts == {T.JOINT_STATES: n, T.TORQUE: n, T.CLOCK: n} == mcap_counts(bag)
    for series in (data.joint_states, data.torque):  # read back in log-time order
        np.testing.assert_array_equal(series.t_ns, np.arange(n) * DT_NS)
        np.testing.assert_array_equal(series.effort, [tau_of(i) for i in range(n)])


# ---- durability: what is on disk before close ------------------------------------------

def snapshot(bag: Path, dst: Path) -> Path:
    """Copy a bag being written, as a SIGKILL at this instant would leave it."""
    shutil.copytree(bag, dst)
    return dst


def test_time_budget_flushes_chunks(tmp_path: Path) -> None:
    bag = tmp_path / "timed"
    with redres_bag.BagWriter(bag, custom_data=CUSTOM, chunk_size=10**9,
                              flush_interval_s=0.05) as w:
        w.add_topic(T.CLOCK, T.TOPIC_TYPES[T.CLOCK])
        w.write(T.CLOCK, 0, redres_bag.clock(0))
        first = redres_bag.repair_bag(snapshot(bag, tmp_path / "s0"))
        time.sleep(0.08)
        w.write(T.CLOCK, 1, redres_bag.clock(1))  # > 50 ms since the last flush: chunk closed
        second = redres_bag.repair_bag(snapshot(bag, tmp_path / "s1"))
        w.write(T.CLOCK, 2, redres_bag.clock(2))  # within the budget: stays in memory
        third = redres_bag.repair_bag(snapshot(bag, tmp_path / "s2"))
    assert first.message_count == 0
    assert second.recovered == third.recovered == {T.CLOCK: 2}
    assert redres_bag.read_bag(tmp_path / "s2").custom_data == CUSTOM


def test_size_budget_bounds_unflushed_bytes(tmp_path: Path) -> None:
    bag = tmp_path / "sized"
    chunk = 4096
    unflushed, worst, grown = 0, 0, 0
    with redres_bag.BagWriter(bag, custom_data={}, chunk_size=chunk, flush_interval_s=None) as w:
        w.add_topic(T.CONTROLLER_STATE, T.TOPIC_TYPES[T.CONTROLLER_STATE])
        size = mcap_file(bag).stat().st_size
        for i in range(500):
            msg = redres_bag.joint_state(i, FIELDS, cs_of(i), np.zeros(11), np.zeros(11))
            raw = redres_bag.typestore().serialize_cdr(msg, msg.__msgtype__)
            w.write_raw(T.CONTROLLER_STATE, i, raw)
            unflushed += 31 + len(raw)
            new = mcap_file(bag).stat().st_size
            if new != size:
                size, unflushed, grown = new, 0, grown + 1
            worst = max(worst, unflushed)
    assert grown >= 500 * (31 + len(raw)) // (chunk + 31 + len(raw))
    assert 0 < worst <= chunk


def test_flush_thread_flushes_without_writes(tmp_path: Path) -> None:
    bag = tmp_path / "bg"
    with redres_bag.BagWriter(bag, custom_data={}, chunk_size=10**9, flush_interval_s=0.05,
                         flush_thread=True) as w:
        w.add_topic(T.CLOCK, T.TOPIC_TYPES[T.CLOCK])
        w.write(T.CLOCK, 0, redres_bag.clock(0))
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline:
            time.sleep(0.05)
            rep = redres_bag.repair_bag(snapshot(bag, tmp_path / f"s{time.monotonic_ns()}"))
            if rep.message_count == 1:
                break
        assert rep.recovered == {T.CLOCK: 1}


# ---- crash repair -------------------------------------------------------------------------

def chunk_table(bag: Path) -> list[tuple[int, int, dict[str, int]]]:
    """(start, end, messages per topic) of every chunk, from the mcap library's summary."""
    out = []
    with open(mcap_file(bag), "rb") as fh:
        summary = make_reader(fh).get_summary()
        assert summary is not None
        for ci in summary.chunk_indexes:
            fh.seek(ci.chunk_start_offset + 9)
            chunk = Chunk.read(ReadDataStream(fh))
            per: dict[str, int] = {}
            for r in breakup_chunk(chunk, validate_crc=True):
                if isinstance(r, Message):
                    topic = summary.channels[r.channel_id].topic
                    per[topic] = per.get(topic, 0) + 1
            out.append((ci.chunk_start_offset, ci.chunk_start_offset + ci.chunk_length, per))
    return out


def expected_after_cut(table: list[tuple[int, int, dict[str, int]]], cut: int) -> dict[str, int]:
    want: dict[str, int] = {}
    for _, end, per in table:
        if end <= cut:
            for k, v in per.items():
                want[k] = want.get(k, 0) + v
    return want


def check_repaired(bag: Path, want: dict[str, int]) -> None:
    assert redres_bag.is_complete(bag)
    data = redres_bag.read_bag(bag)
    nonzero = {k: v for k, v in data.counts.items() if v}
    assert nonzero == want
    assert mcap_counts(bag) == want
    assert {k: v for k, v in anyreader_counts(bag).items() if v} == want
    assert {k: v for k, v in metadata_counts(bag).items() if v} == want
    assert metadata(bag)["message_count"] == sum(want.values())
    assert data.custom_data == CUSTOM
    check_step_prefix(data, want)


def test_repair_truncated_at_many_offsets(tmp_path: Path) -> None:
    src = tmp_path / "full"
    n = 160
    with redres_bag.BagWriter(src, custom_data=CUSTOM, chunk_size=3000, flush_interval_s=None) as w:
        for topic, typ in T.TOPIC_TYPES.items():
            w.add_topic(topic, typ)
        preliminary = (src / "metadata.yaml").read_text()
        write_steps(w, range(n))
    assert "message_count: 0" in preliminary and "redres.params" in preliminary
    table = chunk_table(src)
    assert len(table) > 20
    size = mcap_file(src).stat().st_size
    rng = np.random.default_rng(7)
    cuts = {9, 40, size - 1, size - 37, table[-1][1] + 5}
    for start, end, _ in table[:2] + [table[len(table) // 2], table[-1]]:
        cuts |= {start - 1, start, start + 1, start + 20, (start + end) // 2, end - 1, end, end + 1}
    cuts |= set(rng.integers(table[0][0], size, 6).tolist())
    full = expected_counts(n)
    for cut in sorted(cuts):
        bag = tmp_path / f"cut{cut}"
        shutil.copytree(src, bag)
        with open(mcap_file(bag), "r+b") as fh:
            fh.truncate(cut)
        (bag / "metadata.yaml").write_text(preliminary)
        assert not redres_bag.is_complete(bag)
        with pytest.raises(redres_bag.BagFormatError, match="repair"):
            redres_bag.read_bag(bag)
        original = mcap_file(bag).read_bytes()
        want = expected_after_cut(table, cut) if cut < table[-1][1] + 1 else full
        rep = redres_bag.repair_bag(bag)
        assert {k: v for k, v in rep.recovered.items() if v} == want, cut
        assert rep.message_count == sum(want.values())
        assert rep.bytes_total == cut and rep.bytes_used <= cut
        assert rep.original_path is not None and rep.original_path.read_bytes() == original
        assert (bag / "metadata.yaml.orig").read_text() == preliminary
        check_repaired(bag, want)
        if want:
            assert rep.start_ns == 0 and rep.end_ns == (want[T.CLOCK] - 1) * DT_NS
        if cut % 3 == 0:
            again = redres_bag.repair_bag(bag)  # a repaired bag is complete: nothing to do
            assert again.already_complete and again.recovered == rep.recovered


def test_repair_after_crash_while_closing(tmp_path: Path) -> None:
    """Finished MCAP but preliminary metadata.yaml (killed between the two)."""
    bag = tmp_path / "closing"
    with redres_bag.BagWriter(bag, custom_data=CUSTOM) as w:
        for topic, typ in T.TOPIC_TYPES.items():
            w.add_topic(topic, typ)
        preliminary = (bag / "metadata.yaml").read_text()
        write_steps(w, range(90))
    (bag / "metadata.yaml").write_text(preliminary)
    assert not redres_bag.is_complete(bag)
    with pytest.raises(redres_bag.BagFormatError, match="lists 0 messages.*holds 453 .*repair"):
        redres_bag.read_bag(bag)
    rep = redres_bag.repair_bag(bag)
    assert not rep.already_complete and rep.recovered == expected_counts(90)
    check_repaired(bag, expected_counts(90))


def test_repair_without_metadata_yaml(tmp_path: Path) -> None:
    bag = tmp_path / "nometa"
    write_run(bag, 60, chunk_size=2048)
    (bag / "metadata.yaml").unlink()
    with open(mcap_file(bag), "r+b") as fh:
        fh.truncate(mcap_file(bag).stat().st_size - 100)
    rep = redres_bag.repair_bag(bag)
    assert rep.recovered == expected_counts(60)
    check_repaired(bag, expected_counts(60))  # custom_data from the MCAP 'redres' record


CHILD = textwrap.dedent("""
    import os, signal, sys
    from pathlib import Path
    sys.path[:0] = {paths!r}
    sys.path.insert(0, {testdir!r})
    import test_bagio as tb
    import redres_bag
    from redres_core import topics as T
    w = redres_bag.BagWriter(Path({bag!r}), custom_data=tb.CUSTOM, chunk_size={chunk},
                        flush_interval_s=None)
    for topic, typ in T.TOPIC_TYPES.items():
        w.add_topic(topic, typ)
    tb.write_steps(w, range({n}))
    os.kill(os.getpid(), signal.SIGKILL)
""")


def record_sizes(n: int) -> list[tuple[str, int]]:
    """(topic, MCAP message record size) of every message of an n-step run, in write order."""
    ts = redres_bag.typestore()
    out: list[tuple[str, int]] = []

    class Sizer:
        def write(self, topic: str, t: int, msg: object) -> None:
            out.append((topic, 31 + len(ts.serialize_cdr(msg, T.TOPIC_TYPES[topic]))))

    write_steps(Sizer(), range(n))  # type: ignore[arg-type]
    return out


@pytest.mark.skipif(not hasattr(signal, "SIGKILL"), reason="needs SIGKILL")
def test_sigkilled_writer_is_repaired_within_the_chunk_bound(tmp_path: Path) -> None:
    bag = tmp_path / "killed"
    n, chunk = 400, 8192
    code = CHILD.format(paths=SRC_PATHS, testdir=str(Path(__file__).parent), bag=str(bag),
                        chunk=chunk, n=n)
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    assert not redres_bag.is_complete(bag)
    with pytest.raises(redres_bag.BagFormatError, match="incomplete.*repair"):
        redres_bag.read_bag(bag)
    assert metadata(bag)["custom_data"] == CUSTOM  # the preliminary metadata says what it is
    original = mcap_file(bag).read_bytes()
    rep = redres_bag.repair_bag(bag)
    assert rep.original_path is not None and rep.original_path.read_bytes() == original
    got = {k: v for k, v in rep.recovered.items() if v}
    check_repaired(bag, got)  # every recovered message is a correct prefix of its topic
    sizes = record_sizes(n)
    kept = dict(got)
    lost_bytes = 0
    for topic, size in sizes:  # messages are recovered in write order: the rest is lost
        if kept.get(topic, 0):
            kept[topic] -= 1
        else:
            lost_bytes += size
    assert all(v == 0 for v in kept.values())
    assert 0 < lost_bytes <= chunk  # at most the chunk that was still in memory
    assert got[T.CLOCK] >= n - chunk // 1000  # ~1 kB of records per step
    assert str(rep).startswith(str(bag))


# ---- errors -------------------------------------------------------------------------------

def test_not_a_bag_errors_name_the_path(tmp_path: Path, small_bag: Path) -> None:
    nometa = tmp_path / "nometa"
    nometa.mkdir()
    with pytest.raises(redres_bag.BagFormatError) as err:
        redres_bag.read_bag(nometa)
    assert err.value.path == nometa
    assert str(err.value) == f"{nometa}: not a rosbag2 bag (no metadata.yaml)"
    assert "\n" not in str(err.value)

    notmcap = tmp_path / "notmcap"
    shutil.copytree(small_bag, notmcap)
    mcap_file(notmcap).write_bytes(b"SQLite format 3\x00" + bytes(100))
    with pytest.raises(redres_bag.BagFormatError, match=f"^{notmcap}: .* is not an MCAP file$"):
        redres_bag.read_bag(notmcap)
    with pytest.raises(redres_bag.BagFormatError, match="not an MCAP file"):
        redres_bag.repair_bag(notmcap)
    assert not redres_bag.is_complete(notmcap)

    plain = tmp_path / "plain.txt"
    plain.write_text("hello")
    with pytest.raises(redres_bag.BagFormatError, match=f"^{plain}: not a bag directory"):
        redres_bag.read_bag(plain)
    missing = tmp_path / "missing"
    with pytest.raises(redres_bag.BagFormatError, match=f"^{missing}: does not exist$"):
        redres_bag.read_bag(missing)
    with pytest.raises(redres_bag.BagFormatError, match="does not exist"):
        redres_bag.repair_bag(missing)
    with pytest.raises(redres_bag.BagFormatError, match="no MCAP file"):
        redres_bag.repair_bag(nometa)

    badyaml = tmp_path / "badyaml"
    shutil.copytree(small_bag, badyaml)
    (badyaml / "metadata.yaml").write_text("rosbag2_bagfile_information: [unclosed\n")
    with pytest.raises(redres_bag.BagFormatError, match=f"^{badyaml}: unreadable metadata.yaml"):
        redres_bag.read_bag(badyaml)
    for p in (nometa, plain, missing, badyaml):
        assert not redres_bag.is_complete(p)
    assert issubclass(redres_bag.BagFormatError, redres_bag.BagError)


def test_require_names_bag_and_everything_missing(small_bag: Path, tmp_path: Path) -> None:
    data = redres_bag.read_bag(small_bag)
    data.require(list(T.TOPIC_TYPES), [T.META_PARAMS, T.META_SCENARIO])
    bag = tmp_path / "partial"
    with redres_bag.BagWriter(bag, custom_data={T.META_SCENARIO: "x"}) as w:
        w.add_topic(T.CLOCK, T.TOPIC_TYPES[T.CLOCK])
        w.add_topic(T.TORQUE, T.TOPIC_TYPES[T.TORQUE])
        w.write(T.CLOCK, 0, redres_bag.clock(0))
    part = redres_bag.read_bag(bag)
    with pytest.raises(redres_bag.BagFormatError) as err:
        part.require([T.CLOCK, T.TORQUE, T.JOINT_STATES], [T.META_SCENARIO, T.META_PARAMS])
    assert str(err.value) == (f"{bag}: missing or empty topics /redres/torque, /joint_states; "
                              "missing custom_data keys redres.params")
    part.require([T.CLOCK], [T.META_SCENARIO])


# ---- speed --------------------------------------------------------------------------------

def test_read_bag_of_a_5s_1khz_run(tmp_path: Path) -> None:
    """A whole 5 s run at 1 kHz reads back complete (its speed: bench/bench_bag_read.py)."""
    bag = tmp_path / "five_seconds"
    n = 5000
    t0 = time.perf_counter()
    write_run(bag, n)
    t_write = time.perf_counter() - t0
    redres_bag.read_bag(bag)  # warm-up (type compilation, caches)
    best = float("inf")
    for _ in range(3):
        t0 = time.perf_counter()
        data = redres_bag.read_bag(bag)
        best = min(best, time.perf_counter() - t0)
    total = sum(data.counts.values())
    print(f"\nwrite {total} msgs: {t_write:.2f} s ({total / t_write:.0f} msg/s incl. message "
          f"building); read_bag: {best:.3f} s")
    assert data.counts == expected_counts(n)
    check_step_prefix(data, data.counts)
