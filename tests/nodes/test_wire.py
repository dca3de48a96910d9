"""The serialised templates of :mod:`redres_core.wire` against rclpy's own (de)serialisation:
what a subscriber (and the recorder, and a viewer) decodes from the template's bytes is the
message the nodes would have built, field for field."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("rclpy")


def _rng() -> np.random.Generator:
    return np.random.default_rng(7)


@pytest.mark.parametrize("names", [["joint1", "joint2", "joint3"],
                                   [f"field_{i}" for i in range(11)], ["ü", "a" * 13]])
@pytest.mark.parametrize("t_ns", [0, 1_000_000, 999_999_999, 12_345_678_901])
def test_joint_state_template_decodes_to_the_message(names: list[str], t_ns: int) -> None:
    from rclpy.serialization import deserialize_message, serialize_message
    from sensor_msgs.msg import JointState

    from redres_core.wire import JointStateTemplate
    from redres_ros.common import joint_state

    q, v, e = _rng().normal(size=(3, len(names))) * 1e3
    got = deserialize_message(JointStateTemplate(names).encode(t_ns, q, v, e), JointState)
    want = joint_state(t_ns, names, q, v, e)
    assert got == want
    assert deserialize_message(serialize_message(want), JointState) == got
    assert np.array_equal(np.array(got.effort), e)        # the doubles, bit for bit


def test_template_is_reused_without_leaking_the_previous_values() -> None:
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState

    from redres_core.wire import JointStateTemplate

    tpl = JointStateTemplate(["a", "b"])
    first = tpl.encode(5, [1.0, 2.0], [3.0, 4.0], [5.0, 6.0])
    second = tpl.encode(6, [np.nan, -0.0], [np.inf, 1e-300], [0.0, 0.0])
    assert deserialize_message(first, JointState).position.tolist() == [1.0, 2.0]
    m = deserialize_message(second, JointState)
    assert m.header.stamp.nanosec == 6 and np.isnan(m.position[0])
    assert np.signbit(m.position[1]) and m.velocity[0] == np.inf
    with pytest.raises(ValueError, match="expected 2 values"):
        tpl.encode(0, [1.0], [1.0, 2.0], [1.0, 2.0])


def test_reference_and_clock_templates_decode_to_the_messages() -> None:
    from builtin_interfaces.msg import Duration
    from rclpy.serialization import deserialize_message
    from rosgraph_msgs.msg import Clock
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    from redres_core.wire import ReferenceTemplate, clock_bytes
    from redres_ros.common import f64, to_stamp

    assert deserialize_message(clock_bytes(5_000_000_123), Clock).clock == to_stamp(
        5_000_000_123)
    for axes in (["x", "y"], ["x", "y", "z"]):
        tpl = ReferenceTemplate(axes)
        for t_ns in (0, 1_000_000, 2_500_000_000):
            rd, rd_dot, rd_ddot = _rng().normal(size=(3, len(axes)))
            s, sdot = 0.25, -1.5
            got = deserialize_message(tpl.encode(t_ns, rd, rd_dot, rd_ddot, s, sdot),
                                      JointTrajectory)
            want = JointTrajectory(joint_names=axes)
            want.header.stamp = to_stamp(t_ns)
            sec, nanosec = divmod(t_ns, 1_000_000_000)
            want.points = [JointTrajectoryPoint(
                positions=f64(rd), velocities=f64(rd_dot), accelerations=f64(rd_ddot),
                effort=f64((s, sdot)), time_from_start=Duration(sec=sec, nanosec=nanosec))]
            assert got == want
