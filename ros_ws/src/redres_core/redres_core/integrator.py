r"""Fixed-step integrators of the plant :math:`\dot q = v,\ \dot v = \mathrm{ABA}(q, v, \tau)`.

The torque is held constant over each step (zero-order hold), as a digital controller
applies it. Forward dynamics is Pinocchio's ABA, :math:`a = M^{-1}(\tau - n)`.

``rk4`` (default)
    .. math::

        k_1 = f(x), \; k_2 = f(x + \tfrac{h}{2}k_1), \; k_3 = f(x + \tfrac{h}{2}k_2), \;
        k_4 = f(x + h k_3), \quad x^+ = x + \tfrac{h}{6}(k_1 + 2k_2 + 2k_3 + k_4)

``euler``
    :math:`q^+ = q + h v,\ v^+ = v + h a(q, v)`

``semi_implicit_euler``
    :math:`v^+ = v + h a(q, v),\ q^+ = q + h v^+` (symplectic for conservative systems)
"""

from __future__ import annotations

from collections.abc import Callable

from redres_core.errors import ConfigError
from redres_core.model import FloatArray, Robot

StepFn = Callable[[Robot, FloatArray, FloatArray, FloatArray, float],
                  tuple[FloatArray, FloatArray]]


def rk4_step(robot: Robot, q: FloatArray, v: FloatArray, tau: FloatArray,
             dt: float) -> tuple[FloatArray, FloatArray]:
    """One classical Runge-Kutta step of length dt [s] under constant tau [N m]."""
    h2 = 0.5 * dt
    a1 = robot.aba(q, v, tau)
    v2 = v + h2 * a1
    a2 = robot.aba(q + h2 * v, v2, tau)
    v3 = v + h2 * a2
    a3 = robot.aba(q + h2 * v2, v3, tau)
    v4 = v + dt * a3
    a4 = robot.aba(q + dt * v3, v4, tau)
    h6 = dt / 6.0
    q_next = q + h6 * (v + 2.0 * (v2 + v3) + v4)
    v_next = v + h6 * (a1 + 2.0 * (a2 + a3) + a4)
    return q_next, v_next


def euler_step(robot: Robot, q: FloatArray, v: FloatArray, tau: FloatArray,
               dt: float) -> tuple[FloatArray, FloatArray]:
    """One explicit Euler step of length dt [s]."""
    a = robot.aba(q, v, tau)
    return q + dt * v, v + dt * a


def semi_implicit_euler_step(robot: Robot, q: FloatArray, v: FloatArray, tau: FloatArray,
                             dt: float) -> tuple[FloatArray, FloatArray]:
    """One semi-implicit (symplectic) Euler step of length dt [s]."""
    v_next = v + dt * robot.aba(q, v, tau)
    return q + dt * v_next, v_next


INTEGRATORS: dict[str, StepFn] = {
    "rk4": rk4_step,
    "euler": euler_step,
    "semi_implicit_euler": semi_implicit_euler_step,
}


def get_integrator(name: str) -> StepFn:
    """The step function called ``name``.

    Raises:
        ConfigError: unknown integrator (names the parameter ``integrator``).
    """
    try:
        return INTEGRATORS[name]
    except KeyError as err:
        raise ConfigError(f"unknown integrator '{name}' ({', '.join(INTEGRATORS)})",
                          name="integrator") from err
