"""Robot model: a URDF loaded by Pinocchio, and the terms the law and the plant need.

The default robot is the seed's planar 3R arm (tables 1-3): links of length a_i along the
x axis of their frame, joints about z, uniform rods of mass m_i with the centre of mass at
``com_fractions[i] * a_i`` and inertia :math:`m_i a_i^2 / 12` about it. The arm moves in
the vertical x-y plane of the base, gravity acts along -y. The task point is the frame
``ee`` at the tip of the last link, and the task is its (x, y) position.

Nothing here is specific to three joints: any serial URDF with revolute/prismatic joints
(``nq == nv``) and a frame named by ``robot.ee_frame`` works.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt
import pinocchio as pin

from redres_core.errors import ModelError

FloatArray = npt.NDArray[np.float64]

#: Rows of the frame's linear velocity that make the task: x and y of the base.
TASK_AXES: tuple[int, ...] = (0, 1)


@dataclass(frozen=True)
class ArmParams:
    """Geometry and masses of the generated planar arm (SI units).

    Attributes:
        link_lengths: a_i [m].
        link_masses: m_i [kg].
        com_fractions: dc_i / a_i [-].
        effort_limits: joint torque limits [N m].
    """

    link_lengths: tuple[float, ...]
    link_masses: tuple[float, ...]
    com_fractions: tuple[float, ...]
    effort_limits: tuple[float, ...]

    def __post_init__(self) -> None:
        sizes = {len(self.link_lengths), len(self.link_masses), len(self.com_fractions),
                 len(self.effort_limits)}
        if len(sizes) != 1:
            raise ModelError(
                "robot.link_lengths, robot.link_masses, robot.com_fractions and "
                "robot.effort_limits must have the same length, got "
                f"{len(self.link_lengths)}, {len(self.link_masses)}, "
                f"{len(self.com_fractions)}, {len(self.effort_limits)}")


def planar_arm_urdf(arm: ArmParams, *, name: str = "redres_planar_arm") -> str:
    """Return the URDF text of a planar serial arm of uniform rods.

    Joint i is revolute about z at the tip of link i-1; link i lies along its x axis.
    The rod inertia about its centre is :math:`I = m a^2 / 12` about y and z (a thin rod
    along x has none about x; a tiny positive value keeps the URDF physical).
    """
    parts = [f'<?xml version="1.0"?>\n<robot name="{name}">', '  <link name="base_link"/>']
    parent = "base_link"
    offset = 0.0
    for i, (length, mass, frac, effort) in enumerate(
            zip(arm.link_lengths, arm.link_masses, arm.com_fractions, arm.effort_limits,
                strict=True), start=1):
        inertia = mass * length**2 / 12.0
        tiny = 1e-9 * max(inertia, 1e-12)
        parts.append(
            f'  <joint name="joint{i}" type="revolute">\n'
            f'    <parent link="{parent}"/>\n    <child link="link{i}"/>\n'
            f'    <origin xyz="{offset!r} 0 0" rpy="0 0 0"/>\n'
            '    <axis xyz="0 0 1"/>\n'
            f'    <limit lower="-1000" upper="1000" effort="{effort!r}" velocity="1000"/>\n'
            '  </joint>')
        parts.append(
            f'  <link name="link{i}">\n    <inertial>\n'
            f'      <origin xyz="{frac * length!r} 0 0" rpy="0 0 0"/>\n'
            f'      <mass value="{mass!r}"/>\n'
            f'      <inertia ixx="{tiny!r}" ixy="0" ixz="0" iyy="{inertia!r}" iyz="0" '
            f'izz="{inertia!r}"/>\n'
            '    </inertial>\n  </link>')
        parent = f"link{i}"
        offset = length
    parts.append(
        '  <joint name="ee_joint" type="fixed">\n'
        f'    <parent link="{parent}"/>\n    <child link="ee"/>\n'
        f'    <origin xyz="{offset!r} 0 0" rpy="0 0 0"/>\n  </joint>')
    parts.append('  <link name="ee"/>\n</robot>\n')
    return "\n".join(parts)


@dataclass(slots=True)
class Terms:
    """Everything the law needs at one state (q, v), in SI units.

    Attributes:
        M: joint-space inertia matrix, symmetric (nv x nv) [kg m^2].
        nle: n = c(q, v) (+ g(q) with gravity) [N m].
        r: task position f(q) [m].
        J: task Jacobian (ntask x nv) [m/rad].
        dJv: task drift J'(q, v) v [m/s^2].
    """

    M: FloatArray
    nle: FloatArray
    r: FloatArray
    J: FloatArray
    dJv: FloatArray


class Robot:
    """A Pinocchio model plus one data buffer, with the quantities of the seed's law.

    Each instance owns its ``pin.Data``; the controller and the plant each make their own.

    Args:
        urdf: URDF text.
        ee_frame: name of the task frame.
        gravity: gravity vector of the base [m/s^2] (zeros for no gravity).
    """

    def __init__(self, urdf: str, *, ee_frame: str = "ee",
                 gravity: Sequence[float] = (0.0, -9.81, 0.0)) -> None:
        try:
            self.model = pin.buildModelFromXML(urdf)
        except (RuntimeError, ValueError) as err:
            raise ModelError(f"Pinocchio cannot build a model from the URDF: {err}") from err
        if self.model.nq != self.model.nv:
            raise ModelError(f"the model has nq={self.model.nq} != nv={self.model.nv}; only "
                             "revolute/prismatic joints are supported")
        if not self.model.existFrame(ee_frame):
            raise ModelError(f"the URDF has no frame '{ee_frame}' (robot.ee_frame)")
        self.ee_frame = ee_frame
        self.frame_id = self.model.getFrameId(ee_frame)
        self.model.gravity.linear = np.asarray(gravity, dtype=float)
        self.data = self.model.createData()
        self.nq: int = self.model.nq
        self.nv: int = self.model.nv
        self.ntask: int = len(TASK_AXES)
        self.joint_names: list[str] = [str(n) for n in self.model.names[1:]]
        self.effort_limits: FloatArray = np.array(self.model.effortLimit, dtype=float)
        self._axes = list(TASK_AXES)
        self._task = slice(TASK_AXES[0], TASK_AXES[-1] + 1)
        if list(range(TASK_AXES[0], TASK_AXES[-1] + 1)) != self._axes:
            raise ModelError(f"task axes {TASK_AXES} must be contiguous")
        self._zero = np.zeros(self.nv)

    def copy(self) -> Robot:
        """Return a robot on the same model with its own ``pin.Data``."""
        clone = object.__new__(Robot)
        clone.__dict__.update(self.__dict__)
        clone.model = self.model.copy()
        clone.data = clone.model.createData()
        return clone

    # --- dynamics --------------------------------------------------------------------
    def M(self, q: FloatArray) -> FloatArray:  # noqa: N802 (Pinocchio's vocabulary)
        """Joint-space inertia matrix M(q), symmetric [kg m^2] (Pinocchio CRBA)."""
        return pin.crba(self.model, self.data, q).copy()

    def nle(self, q: FloatArray, v: FloatArray) -> FloatArray:
        """Non-linear effects c(q, v) + g(q) [N m] (g = 0 without gravity)."""
        return np.array(pin.nonLinearEffects(self.model, self.data, q, v))

    def gravity(self, q: FloatArray) -> FloatArray:
        """Generalized gravity g(q) [N m]."""
        return np.array(pin.computeGeneralizedGravity(self.model, self.data, q))

    def aba(self, q: FloatArray, v: FloatArray, tau: FloatArray) -> FloatArray:
        """Forward dynamics a = M^-1 (tau - nle) by Pinocchio's ABA [rad/s^2]."""
        return pin.aba(self.model, self.data, q, v, tau)

    def energy(self, q: FloatArray, v: FloatArray) -> tuple[float, float]:
        """Kinetic and potential energy [J] at (q, v)."""
        kinetic = pin.computeKineticEnergy(self.model, self.data, q, v)
        potential = pin.computePotentialEnergy(self.model, self.data, q)
        return float(kinetic), float(potential)

    # --- kinematics ------------------------------------------------------------------
    def ee_position(self, q: FloatArray) -> FloatArray:
        """Task position f(q): (x, y) of the task frame in the base [m]."""
        pin.framesForwardKinematics(self.model, self.data, q)
        return np.array(self.data.oMf[self.frame_id].translation[self._axes])

    def jacobian(self, q: FloatArray) -> FloatArray:
        """Task Jacobian J(q) = df/dq (ntask x nv) [m/rad]."""
        full = pin.computeFrameJacobian(self.model, self.data, q, self.frame_id,
                                        pin.LOCAL_WORLD_ALIGNED)
        return np.array(full[self._axes])

    def dJv(self, q: FloatArray, v: FloatArray) -> FloatArray:  # noqa: N802
        """Task drift J'(q, v) v: the task acceleration at zero joint acceleration [m/s^2]."""
        pin.forwardKinematics(self.model, self.data, q, v, self._zero)
        acc = pin.getFrameClassicalAcceleration(self.model, self.data, self.frame_id,
                                                pin.LOCAL_WORLD_ALIGNED)
        return np.array(acc.linear[self._axes])

    def terms(self, q: FloatArray, v: FloatArray) -> Terms:
        """M, n, f(q), J and J'v at (q, v) in one pass over the model.

        Pinocchio's Python ``crba`` returns the full symmetric M (its binding fills the
        lower triangle); the tests check the symmetry.
        """
        model, data, fid, ax = self.model, self.data, self.frame_id, self._task
        pin.forwardKinematics(model, data, q, v, self._zero)
        acc = pin.getFrameClassicalAcceleration(model, data, fid, pin.LOCAL_WORLD_ALIGNED)
        pin.computeJointJacobians(model, data, q)
        jac = pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)
        mass = pin.crba(model, data, q).copy()
        nle = pin.nonLinearEffects(model, data, q, v)
        placement = pin.updateFramePlacement(model, data, fid)
        return Terms(M=mass, nle=nle.copy(), r=placement.translation[ax].copy(),
                     J=jac[ax].copy(), dJv=acc.linear[ax].copy())


def gravity_vector(params: Mapping[str, object]) -> tuple[float, float, float]:
    """Gravity of the base from the ``gravity`` and ``g`` parameters [m/s^2]."""
    if not params["gravity"]:
        return (0.0, 0.0, 0.0)
    g = params["g"]
    assert isinstance(g, float)
    return (0.0, -g, 0.0)


def urdf_from_params(params: Mapping[str, object]) -> str:
    """URDF text of the scenario: the file ``robot.urdf`` or the generated arm."""
    path = params.get("robot.urdf", "")
    if path:
        try:
            return Path(str(path)).read_text(encoding="utf-8")
        except OSError as err:
            raise ModelError(f"robot.urdf '{path}' cannot be read: {err}") from err

    def floats(name: str) -> tuple[float, ...]:
        value = params[name]
        assert isinstance(value, list)
        return tuple(float(x) for x in value)

    return planar_arm_urdf(ArmParams(floats("robot.link_lengths"),
                                     floats("robot.link_masses"),
                                     floats("robot.com_fractions"),
                                     floats("robot.effort_limits")))


def robot_from_params(params: Mapping[str, object]) -> Robot:
    """Build the :class:`Robot` of a flat parameter dict."""
    return Robot(urdf_from_params(params), ee_frame=str(params["robot.ee_frame"]),
                 gravity=gravity_vector(params))
