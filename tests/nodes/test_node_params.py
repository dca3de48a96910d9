"""Parameters of a node in-process: declared from the schema, integers taken as doubles."""

from __future__ import annotations

import os

import pytest

rclpy = pytest.importorskip("rclpy")


@pytest.fixture()
def controller():
    from rclpy.context import Context

    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    ctx = Context()
    rclpy.init(args=[], context=ctx, domain_id=118)
    from redres_controller import controller_node

    node = controller_node.ControllerNode(context=ctx)
    yield node
    node.destroy_node()
    rclpy.try_shutdown(context=ctx)


def test_integer_for_a_double_is_taken_as_the_double(controller) -> None:
    from rclpy.parameter import Parameter

    [res] = controller.set_parameters([Parameter("k", Parameter.Type.INTEGER, 1)])
    assert res.successful, res.reason
    assert controller.get_parameter("k").value == 1.0
    assert controller.get_parameter("k").type_ is Parameter.Type.DOUBLE
    [res] = controller.set_parameters([Parameter("kp", Parameter.Type.INTEGER_ARRAY,
                                                 [300, 200])])
    assert res.successful and list(controller.get_parameter("kp").value) == [300.0, 200.0]
    # unconfigured: no law yet; configure builds it from the values set meanwhile
    assert controller.controller is None and controller.staged is None
    from rclpy.lifecycle import TransitionCallbackReturn

    assert controller.trigger_configure() == TransitionCallbackReturn.SUCCESS
    assert controller.controller.cfg.k == 1.0
    assert list(controller.controller.cfg.kp) == [300.0, 200.0]
    # configured: a change is staged for the next step
    [res] = controller.set_parameters([Parameter("k", Parameter.Type.INTEGER, 2)])
    assert res.successful and controller.staged is not None and controller.staged.k == 2.0
    assert controller.controller.cfg.k == 1.0


@pytest.mark.parametrize(("param", "needle"), [
    (("k", "STRING", "x"), "Wrong parameter type"),
    (("k", "DOUBLE", float("nan")), "out of range"),   # rclpy's range check speaks first
    (("k", "DOUBLE", 1e9), "out of range"),
    (("pinv", "STRING", "fast"), "one of"),
    (("kp", "DOUBLE_ARRAY", [1.0, 2.0, 3.0]), "2 elements"),
])
def test_bad_values_are_refused_with_a_reason(controller, param, needle) -> None:
    from rclpy.parameter import Parameter

    name, kind, value = param
    before = controller.get_parameter(name).value
    [res] = controller.set_parameters([Parameter(name, getattr(Parameter.Type, kind), value)])
    assert not res.successful and needle in res.reason, res.reason
    assert controller.get_parameter(name).value == before
