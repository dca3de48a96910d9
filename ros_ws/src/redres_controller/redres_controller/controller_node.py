"""Controller node ``redres_controller``: the k-weighted torque law as a ROS node.

Subscribes to ``/joint_states`` and ``/redres/reference``, publishes ``/redres/torque``
(stamped with the joint state it answers) and ``/redres/controller_state``. The law is
:class:`redres_core.law.Controller`; this node only converts messages.

In lockstep mode the torque for the state at t_i uses the reference stamped exactly t_i
(waiting for it if it comes after the state). In realtime mode it uses the newest
reference not later than t_i (zero-order hold).

``k``, the gains, ``damping``, ``pinv`` and ``regularization`` can be changed while a run
goes on through the standard parameter services (``redres param set`` or
``ros2 param set``); a value the schema refuses is rejected with its reason and the law
keeps the old one; an accepted one applies from the next control step.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from rclpy.node import Node
from rclpy.parameter import Parameter
from redres_core import topics
from redres_core.errors import ConfigError, LawError
from redres_core.law import Controller, LawConfig, Reference
from redres_core.model import robot_from_params
from redres_core.params import NODE_CONTROLLER, check_lengths
from redres_core.sim import RUNTIME_CONTROLLER_PARAMS, apply_controller_param
from redres_ros.common import RELIABLE_ALL, Stats, Throttle, joint_state, run_node, stamp_ns
from redres_ros.params import declare_schema_params, plain_value, validate_update
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

#: references kept while waiting for their joint state
MAX_PENDING_REFS = 1000


class ControllerNode(Node):
    """The law as a ROS node (see the module docstring)."""

    def __init__(self) -> None:
        super().__init__(NODE_CONTROLLER)
        self.stats = Stats(NODE_CONTROLLER)
        p = declare_schema_params(self, NODE_CONTROLLER)
        robot = robot_from_params(p)
        check_lengths(p, nq=robot.nq, nv=robot.nv, ntask=robot.ntask, node=self.get_name())
        self.controller = Controller(robot, LawConfig.from_params(p))
        self.staged: LawConfig | None = None
        self.names = robot.joint_names
        self.nv = robot.nv
        self.ntask = robot.ntask
        self.limits = robot.effort_limits
        self.gravity = 1.0 if p["gravity"] else 0.0
        self.realtime = p["mode"] == "realtime"
        self.fields = list(topics.CONTROLLER_STATE_FIELDS)
        self.zeros = [0.0] * len(self.fields)
        self.refs: dict[int, Reference] = {}
        self.latest_ref: tuple[int, Reference] | None = None
        self.pending: tuple[int, np.ndarray, np.ndarray] | None = None
        self.throttle = Throttle(1.0)
        self.add_on_set_parameters_callback(
            lambda ps: validate_update(ps, extra=self._check_runtime))
        self.add_post_set_parameters_callback(self._on_params_set)
        self.torque_pub = self.create_publisher(JointState, topics.TORQUE, RELIABLE_ALL)
        self.state_pub = self.create_publisher(JointState, topics.CONTROLLER_STATE,
                                               RELIABLE_ALL)
        self.create_subscription(JointTrajectory, topics.REFERENCE, self._on_reference,
                                 RELIABLE_ALL)
        self.create_subscription(JointState, topics.JOINT_STATES, self._on_joint_state,
                                 RELIABLE_ALL)
        self.get_logger().info(f"controller ready: k = {p['k']}, damping {p['damping']}, "
                               f"pinv {p['pinv']}, gravity {p['gravity']}")

    # --- parameters ---------------------------------------------------------------------
    def _check_runtime(self, name: str, value: object) -> str | None:
        if name not in RUNTIME_CONTROLLER_PARAMS:
            return None
        try:
            apply_controller_param(self.staged or self.controller.cfg, name, value)  # type: ignore[arg-type]
        except (ConfigError, LawError) as err:
            return str(err)
        return None

    def _on_params_set(self, params: Sequence[Parameter]) -> None:
        cfg = self.staged or self.controller.cfg
        changed = []
        for param in params:
            if param.name in RUNTIME_CONTROLLER_PARAMS:
                cfg = apply_controller_param(cfg, param.name, plain_value(param))
                changed.append(f"{param.name} = {param.value}")
        if changed:
            self.staged = cfg
            self.get_logger().info(f"from the next step: {', '.join(changed)}")

    # --- messages -----------------------------------------------------------------------
    def _drop(self, why: str, detail: str) -> None:
        self.stats.dropped[why] += 1
        if self.throttle.ready(why):
            self.get_logger().warning(f"dropped message ({why}): {detail}; "
                                      f"{self.stats.dropped[why]} so far")

    def _on_reference(self, msg: JointTrajectory) -> None:
        if len(msg.points) != 1:
            self._drop("reference_points", f"{len(msg.points)} points instead of 1")
            return
        point = msg.points[0]
        arrays = [np.array(point.positions, dtype=float),
                  np.array(point.velocities, dtype=float),
                  np.array(point.accelerations, dtype=float)]
        if any(a.shape != (self.ntask,) for a in arrays):
            self._drop("reference_length", f"reference arrays of lengths "
                       f"{[len(a) for a in arrays]} for a {self.ntask}-D task")
            return
        if not all(np.isfinite(a).all() for a in arrays):
            self._drop("reference_non_finite", "non-finite reference")
            return
        t_ns = stamp_ns(msg.header.stamp)
        extra = list(point.effort)
        s, sdot = (extra[0], extra[1]) if len(extra) >= 2 else (0.0, 0.0)
        ref = Reference(rd=arrays[0], rd_dot=arrays[1], rd_ddot=arrays[2], s=s, sdot=sdot)
        if self.latest_ref is None or t_ns >= self.latest_ref[0]:
            self.latest_ref = (t_ns, ref)
        if not self.realtime:
            if len(self.refs) >= MAX_PENDING_REFS:
                self.refs.pop(min(self.refs))
            self.refs[t_ns] = ref
        if self.pending is not None and self.pending[0] == t_ns:
            t, q, v = self.pending
            self.pending = None
            self._control(t, q, v, self.refs.pop(t_ns, ref))

    def _on_joint_state(self, msg: JointState) -> None:
        if list(msg.name) != self.names:
            self._drop("wrong_names", f"names {list(msg.name)} != {self.names}")
            return
        if len(msg.position) != self.nv or len(msg.velocity) != self.nv:
            self._drop("wrong_length", f"{len(msg.position)} positions, "
                       f"{len(msg.velocity)} velocities for {self.nv} joints")
            return
        q = np.array(msg.position, dtype=float)
        v = np.array(msg.velocity, dtype=float)
        if not (np.isfinite(q).all() and np.isfinite(v).all()):
            self._drop("non_finite", "non-finite joint state")
            return
        t_ns = stamp_ns(msg.header.stamp)
        if self.realtime:
            if self.latest_ref is None:
                self._drop("no_reference", "no reference received yet")
                return
            self._control(t_ns, q, v, self.latest_ref[1])
            return
        ref = self.refs.pop(t_ns, None)
        for old in [stamp for stamp in self.refs if stamp < t_ns]:
            del self.refs[old]
        if ref is None:
            self.pending = (t_ns, q, v)
            return
        self._control(t_ns, q, v, ref)

    def _control(self, t_ns: int, q: np.ndarray, v: np.ndarray, ref: Reference) -> None:
        if self.staged is not None:
            self.controller.cfg, self.staged = self.staged, None
        cfg = self.controller.cfg
        try:
            out = self.controller.step(q, v, ref)
        except LawError as err:
            self._drop("law_failed", str(err))
            return
        tau = out.tau
        if not np.isfinite(tau).all():
            # never publish a non-finite torque: the plant's timeout / the run ends
            self._drop("non_finite_torque", f"law gave tau = {tau} at cond {out.cond:.3g}")
            return
        saturated = 1.0 if bool((np.abs(tau) > self.limits).any()) else 0.0
        self.torque_pub.publish(joint_state(t_ns, self.names, q, v, tau))
        values = [cfg.k, out.cond, out.task_error, out.r[0], out.r[1], out.rdd_cmd[0],
                  out.rdd_cmd[1], 1.0 if cfg.damping else 0.0, self.gravity,
                  1.0 if cfg.pinv == "robust" else 0.0, saturated]
        self.state_pub.publish(joint_state(t_ns, self.fields, values, self.zeros,
                                           self.zeros))
        self.stats.published[topics.TORQUE] += 1
        self.stats.published[topics.CONTROLLER_STATE] += 1


def main(args: Sequence[str] | None = None) -> None:
    """Entry point of ``redres_controller``."""
    raise SystemExit(run_node(NODE_CONTROLLER, ControllerNode, args))


if __name__ == "__main__":
    main()
