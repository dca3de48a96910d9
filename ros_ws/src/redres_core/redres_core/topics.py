"""The topic contract of redres (see docs/design.md), as constants shared by every part.

Kept free of ROS imports so that the headless simulator, the nodes and the bag tools agree
on names, types and the layout of ``/redres/controller_state`` without a ROS install.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from collections.abc import Sequence

    import numpy as np
    import numpy.typing as npt

CLOCK = "/clock"
JOINT_STATES = "/joint_states"
REFERENCE = "/redres/reference"
TORQUE = "/redres/torque"
CONTROLLER_STATE = "/redres/controller_state"
PARAMETER_EVENTS = "/parameter_events"
DIAGNOSTICS = "/diagnostics"

#: topic -> ROS 2 message type of every topic redres publishes.
TOPIC_TYPES: dict[str, str] = {
    CLOCK: "rosgraph_msgs/msg/Clock",
    JOINT_STATES: "sensor_msgs/msg/JointState",
    REFERENCE: "trajectory_msgs/msg/JointTrajectory",
    TORQUE: "sensor_msgs/msg/JointState",
    CONTROLLER_STATE: "sensor_msgs/msg/JointState",
    PARAMETER_EVENTS: "rcl_interfaces/msg/ParameterEvent",
    DIAGNOSTICS: "diagnostic_msgs/msg/DiagnosticArray",
}

#: topics with exactly one message per simulated step.
STEP_TOPICS: tuple[str, ...] = (CLOCK, JOINT_STATES, REFERENCE, TORQUE, CONTROLLER_STATE)

TASK_AXES_NAMES: tuple[str, ...] = ("x", "y")

#: names (in order) of the values carried by ``/redres/controller_state``.
CONTROLLER_STATE_FIELDS: tuple[str, ...] = (
    "k", "cond", "task_error", "r_x", "r_y", "rdd_cmd_x", "rdd_cmd_y",
    "damping", "gravity", "pinv_robust", "saturated",
)

def controller_state_values(*, k: float, cond: float, task_error: float,
                            r: Sequence[float] | npt.NDArray[np.float64],
                            rdd_cmd: Sequence[float] | npt.NDArray[np.float64],
                            damping: bool, gravity: bool, robust: bool,
                            saturated: bool) -> list[float]:
    """One ``/redres/controller_state`` row, in :data:`CONTROLLER_STATE_FIELDS` order.

    Units: cond [-], task_error [m], r [m], rdd_cmd [m/s^2] (x, y: a sequence or a float
    array, as the law gives them); bools as 0.0/1.0.
    """
    return [float(k), float(cond), float(task_error), float(r[0]), float(r[1]),
            float(rdd_cmd[0]), float(rdd_cmd[1]), 1.0 if damping else 0.0,
            1.0 if gravity else 0.0, 1.0 if robust else 0.0, 1.0 if saturated else 0.0]


#: keys of the bag's custom_data (metadata.yaml) and MCAP metadata record ``redres``.
META_PARAMS = "redres.params"
META_SCENARIO = "redres.scenario"
META_SOURCE = "redres.source"
META_VERSION = "redres.version"
#: messages from publishers outside the launch that the recorder dropped (str of an int).
META_FOREIGN = "redres.foreign_messages"


def dt_to_ns(dt: float) -> int:
    """Step length in integer nanoseconds (the exact time base of every run)."""
    return round(dt * 1e9)


def ns_to_s(t_ns: int) -> float:
    """Seconds of an integer-nanosecond time; the one conversion every part uses."""
    return t_ns * 1e-9
