"""Trajectory node ``redres_traj``: publishes r_d, r'_d, r''_d along the cubic timing law.

For every ``/clock`` tick t it publishes, on ``/redres/reference``, the reference sample
stamped t + dt (one step of preview; at the first tick also the one stamped t), up to
t_end = duration + settle. The controller so holds ref(t_i) when the state at t_i comes,
and a lockstep step costs two transport hops instead of three. The sample is a pure
function of its stamp (:class:`redres_core.traj.Trajectory`), so preview changes no value.
"""

from __future__ import annotations

from collections.abc import Sequence

from builtin_interfaces.msg import Duration
from rclpy.node import Node
from redres_core import topics
from redres_core.model import robot_from_params
from redres_core.params import NODE_TRAJ, check_lengths
from redres_core.sim import n_steps
from redres_core.traj import trajectory_from_params
from redres_ros.common import RELIABLE_ALL, Stats, f64, run_node, stamp_ns, to_stamp
from redres_ros.params import declare_schema_params, validate_update
from rosgraph_msgs.msg import Clock
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint


class TrajNode(Node):
    """The reference generator as a ROS node (see the module docstring)."""

    def __init__(self) -> None:
        super().__init__(NODE_TRAJ)
        self.stats = Stats(NODE_TRAJ)
        p = declare_schema_params(self, NODE_TRAJ)
        robot = robot_from_params(p)
        check_lengths(p, nq=robot.nq, nv=robot.nv, ntask=robot.ntask, node=self.get_name())
        self.trajectory = trajectory_from_params(p, robot)
        self.dt_ns = topics.dt_to_ns(float(p["dt"]))  # type: ignore[arg-type]
        self.t_end_ns = n_steps(p) * self.dt_ns
        self.axes = list(topics.TASK_AXES_NAMES)
        self.last_sent_ns: int | None = None
        self.add_on_set_parameters_callback(lambda ps: validate_update(ps))
        self.pub = self.create_publisher(JointTrajectory, topics.REFERENCE, RELIABLE_ALL)
        self.create_subscription(Clock, topics.CLOCK, self._on_clock, RELIABLE_ALL)
        self.get_logger().info(f"trajectory ready: {p['path']} path over {p['duration']} s")

    def _on_clock(self, msg: Clock) -> None:
        t_ns = stamp_ns(msg.clock)
        if self.last_sent_ns is None or t_ns > self.last_sent_ns:
            self._publish(t_ns)           # first tick, or the preview was missed
        if t_ns + self.dt_ns <= self.t_end_ns:
            self._publish(t_ns + self.dt_ns)

    def _publish(self, t_ns: int) -> None:
        if self.last_sent_ns is not None and t_ns <= self.last_sent_ns:
            return
        ref = self.trajectory.sample(topics.ns_to_s(t_ns))
        msg = JointTrajectory()
        msg.header.stamp = to_stamp(t_ns)
        msg.joint_names = self.axes
        point = JointTrajectoryPoint()
        point.positions = f64(ref.rd)
        point.velocities = f64(ref.rd_dot)
        point.accelerations = f64(ref.rd_ddot)
        point.effort = f64((ref.s, ref.sdot))
        sec, nanosec = divmod(t_ns, 1_000_000_000)
        point.time_from_start = Duration(sec=sec, nanosec=nanosec)
        msg.points = [point]
        self.pub.publish(msg)
        self.last_sent_ns = t_ns
        self.stats.published[topics.REFERENCE] += 1


def main(args: Sequence[str] | None = None) -> None:
    """Entry point of ``redres_traj``."""
    raise SystemExit(run_node(NODE_TRAJ, TrajNode, args))


if __name__ == "__main__":
    main()
