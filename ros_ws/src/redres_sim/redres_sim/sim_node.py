"""Plant node ``redres_sim``: integrates the arm and owns simulated time.

Publishes ``/clock`` and ``/joint_states`` (effort = torque applied over the step that just
ended) and subscribes to ``/redres/torque``. The physics is :class:`redres_core.sim.Plant`.

lockstep (default)
    step i: publish ``/clock`` = t_i and the state at t_i, wait for the torque stamped
    t_i, integrate one step. Deterministic whatever the load; a torque that does not come
    within ``step_timeout`` (wall time) ends the node with exit code 3. When the run is
    complete (t_end = duration + settle, or divergence) the node writes its statistics and
    exits with code 0.
realtime
    a wall-clock timer steps the plant every dt with the last torque received
    (zero-order hold); a torque older than ``watchdog`` is stale: the plant applies zero
    torque plus joint damping until commands return.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence

import numpy as np
from rclpy.node import Node
from rclpy.task import Future
from redres_core import topics
from redres_core.model import robot_from_params
from redres_core.params import NODE_SIM, check_lengths
from redres_core.sim import Plant, n_steps
from redres_ros.common import (EXIT_OK, EXIT_TIMEOUT, RELIABLE_ALL, Stats, Throttle,
                               joint_state, run_node, stamp_ns, to_stamp)
from redres_ros.params import declare_schema_params, validate_update
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

#: joint damping of the safe behaviour (realtime watchdog) [N m s/rad]
SAFE_DAMPING = 20.0


class SimNode(Node):
    """The plant as a ROS node (see the module docstring)."""

    def __init__(self) -> None:
        super().__init__(NODE_SIM)
        self.stats = Stats(NODE_SIM)
        self.done: Future = Future()
        p = declare_schema_params(self, NODE_SIM)
        self.params = p
        robot = robot_from_params(p)
        check_lengths(p, nq=robot.nq, nv=robot.nv, ntask=robot.ntask, node=NODE_SIM)
        self.plant = Plant(robot, p["q0"], float(p["dt"]), str(p["integrator"]))  # type: ignore[arg-type]
        self.names = robot.joint_names
        self.nv = robot.nv
        self.last_step = n_steps(p)
        self.tau_bound = float(p["tau_bound"])  # type: ignore[arg-type]
        self.step_timeout = float(p["step_timeout"])  # type: ignore[arg-type]
        self.realtime = p["mode"] == "realtime"
        self.watchdog_s = float(p["watchdog"])  # type: ignore[arg-type]
        self.add_on_set_parameters_callback(lambda ps: validate_update(ps))
        self.add_post_set_parameters_callback(self._on_params_set)
        self.clock_pub = self.create_publisher(Clock, topics.CLOCK, RELIABLE_ALL)
        self.state_pub = self.create_publisher(JointState, topics.JOINT_STATES, RELIABLE_ALL)
        self.create_subscription(JointState, topics.TORQUE, self._on_torque, RELIABLE_ALL)
        self.create_service(Trigger, "~/start", self._on_start)
        self.running = False
        self.finished = False
        self.diverged = False
        self.reason = ""
        self.last_progress = time.monotonic()
        self.throttle = Throttle(1.0)
        self.latest_tau = np.zeros(self.nv)
        self.latest_tau_wall = -math.inf
        self.stats.extra["run"] = self._run_info()
        if p["autostart"]:
            self._autostart_timer = self.create_timer(0.05, self._try_autostart)
        self.create_timer(0.1, self._check_timeout)
        self.get_logger().info(
            f"plant ready: {self.last_step} steps of {p['dt']} s, {p['integrator']}, "
            f"{p['mode']}, gravity {p['gravity']}"
            + ("" if p["autostart"] else "; waiting for ~/start"))

    # --- control flow -------------------------------------------------------------------
    def _run_info(self) -> dict[str, object]:
        return {"steps": self.plant.step_index, "t_end_ns": self.plant.t_ns,
                "diverged": self.diverged, "reason": self.reason,
                "complete": self.finished}

    def _try_autostart(self) -> None:
        if self.running or self.finished:
            self._autostart_timer.cancel()
            return
        if self.count_publishers(topics.TORQUE) >= 1 and \
                self.state_pub.get_subscription_count() >= 1:
            self._autostart_timer.cancel()
            self._start()

    def _on_start(self, request: Trigger.Request, response: Trigger.Response
                  ) -> Trigger.Response:
        del request
        if self.running or self.finished:
            response.success = False
            response.message = "already started"
            return response
        self._start()
        response.success = True
        response.message = f"started: {self.last_step} steps"
        return response

    def _start(self) -> None:
        self.running = True
        self.last_progress = time.monotonic()
        self.get_logger().info("run started")
        if self.realtime:
            self.create_timer(self.plant.dt, self._realtime_tick)
        self._publish_state()

    def _finish(self, reason: str, *, diverged: bool = False) -> None:
        if self.finished:
            return
        self.running = False
        self.finished = True
        self.diverged = diverged
        self.reason = reason
        self.stats.extra["run"] = self._run_info()
        self.stats.exit_reason = reason
        self.stats.write()
        log = self.get_logger().warning if diverged else self.get_logger().info
        log(f"run complete at t = {topics.ns_to_s(self.plant.t_ns):.3f} s after "
            f"{self.plant.step_index} steps: {reason}")
        self.done.set_result(EXIT_OK)

    def _check_timeout(self) -> None:
        if not self.running or self.realtime or self.done.done():
            return
        waited = time.monotonic() - self.last_progress
        if waited > self.step_timeout:
            msg = (f"no torque for step {self.plant.step_index} (t = "
                   f"{topics.ns_to_s(self.plant.t_ns):.4f} s) within step_timeout "
                   f"{self.step_timeout} s; is redres_controller running?")
            self.get_logger().error(msg)
            self.running = False
            self.stats.exit_reason = msg
            self.stats.extra["run"] = self._run_info()
            self.done.set_result(EXIT_TIMEOUT)

    def _on_params_set(self, params: Sequence[object]) -> None:
        for param in params:
            if getattr(param, "name", "") == "tau_bound":
                self.tau_bound = float(param.value)  # type: ignore[attr-defined]
            elif getattr(param, "name", "") == "step_timeout":
                self.step_timeout = float(param.value)  # type: ignore[attr-defined]
            elif getattr(param, "name", "") == "watchdog":
                self.watchdog_s = float(param.value)  # type: ignore[attr-defined]

    # --- messages -----------------------------------------------------------------------
    def _publish_state(self) -> None:
        t_ns = self.plant.t_ns
        clock = Clock()
        clock.clock = to_stamp(t_ns)
        self.clock_pub.publish(clock)
        self.state_pub.publish(joint_state(t_ns, self.names, self.plant.q, self.plant.v,
                                           self.plant.applied))
        self.stats.published[topics.CLOCK] += 1
        self.stats.published[topics.JOINT_STATES] += 1

    def _drop(self, why: str, detail: str) -> None:
        self.stats.dropped[why] += 1
        if self.throttle.ready(why):
            self.get_logger().warning(f"dropped torque message ({why}): {detail}; "
                                      f"{self.stats.dropped[why]} so far")

    def _parse_torque(self, msg: JointState) -> np.ndarray | None:
        if list(msg.name) != self.names:
            self._drop("wrong_names", f"names {list(msg.name)} != {self.names}")
            return None
        if len(msg.effort) != self.nv:
            self._drop("wrong_length", f"{len(msg.effort)} efforts for {self.nv} joints")
            return None
        tau = np.array(msg.effort, dtype=float)
        if not np.isfinite(tau).all():
            self._drop("non_finite", f"effort {tau}")
            return None
        return tau

    def _on_torque(self, msg: JointState) -> None:
        if self.finished:
            return
        tau = self._parse_torque(msg)
        if tau is None:
            return
        t_ns = stamp_ns(msg.header.stamp)
        if self.realtime:
            self.latest_tau = tau
            self.latest_tau_wall = time.monotonic()
            return
        if not self.running or t_ns != self.plant.t_ns:
            self._drop("stale", f"stamp {t_ns} ns while waiting for {self.plant.t_ns} ns")
            return
        self.last_progress = time.monotonic()
        peak = float(np.abs(tau).max())
        if peak > self.tau_bound:
            self._finish(f"diverged: |tau| = {peak:.4g} N m > tau_bound {self.tau_bound:.4g} "
                         f"at t = {topics.ns_to_s(t_ns):.4f} s", diverged=True)
            return
        if self.plant.step_index >= self.last_step:
            self._finish("complete")
            return
        self.plant.step(tau, peak)
        if not (np.isfinite(self.plant.q).all() and np.isfinite(self.plant.v).all()):
            self._finish(f"diverged: non-finite state at t = "
                         f"{topics.ns_to_s(self.plant.t_ns):.4f} s", diverged=True)
            return
        self._publish_state()

    def _realtime_tick(self) -> None:
        if not self.running:
            return
        if time.monotonic() - self.latest_tau_wall > self.watchdog_s:
            tau = -SAFE_DAMPING * self.plant.v
            self.stats.dropped["watchdog_ticks"] += 1
            if self.throttle.ready("watchdog"):
                self.get_logger().warning("no fresh torque: safe behaviour (zero torque "
                                          "plus joint damping)")
        else:
            tau = self.latest_tau
        if self.plant.step_index >= self.last_step:
            self._finish("complete")
            return
        self.plant.step(tau)
        self._publish_state()


def main(args: Sequence[str] | None = None) -> None:
    """Entry point of ``redres_sim``."""
    raise SystemExit(run_node(NODE_SIM, SimNode, args))


if __name__ == "__main__":
    main()
