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
    import rclpy.node as rnode

    from redres_controller import controller_node

    original = rnode.Node.__init__

    def init(self, name, **kw):                      # the node in our private context
        original(self, name, context=ctx, **kw)

    controller_node.Node.__init__ = init  # type: ignore[method-assign]
    try:
        node = controller_node.ControllerNode()
    finally:
        controller_node.Node.__init__ = original  # type: ignore[method-assign]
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
    assert controller.staged is not None and controller.staged.k == 1.0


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
