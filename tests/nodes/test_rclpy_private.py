"""The private rclpy attributes redres relies on (redres_ros.rclpy_private) still exist and
mean what they meant: fails loudly when a new rclpy changes them."""

from __future__ import annotations

import pytest

rclpy = pytest.importorskip("rclpy")
from rclpy.context import Context  # noqa: E402
from rclpy.node import Node  # noqa: E402

from redres_ros.rclpy_private import RclpyChanged, clock_subscription, parameter_overrides  # noqa: E402


@pytest.fixture()
def context():
    ctx = Context()
    rclpy.init(args=["--ros-args", "-p", "k:=1.5", "-p", "use_sim_time:=true"], context=ctx)
    yield ctx
    rclpy.shutdown(context=ctx)


def test_parameter_overrides_hold_the_command_line(context):
    node = Node("redres_private_probe", context=context)
    try:
        overrides = parameter_overrides(node)
        assert overrides["k"].value == 1.5
    finally:
        node.destroy_node()


def test_clock_subscription_of_use_sim_time(context):
    node = Node("redres_private_probe2", context=context)
    try:
        sub = clock_subscription(node)
        assert sub is not None and callable(sub.callback)
        assert sub.topic_name == "/clock"
    finally:
        node.destroy_node()


def test_a_changed_rclpy_is_reported(context):
    node = Node("redres_private_probe3", context=context)
    try:
        node.__dict__["_parameter_overrides"] = None
        with pytest.raises(RclpyChanged, match="_parameter_overrides"):
            parameter_overrides(node)
    finally:
        node.__dict__["_parameter_overrides"] = {}
        node.destroy_node()
