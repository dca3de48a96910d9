r"""Plant integrators (redres_core.integrator) and the Plant wrapper (redres_core.sim).

Energy is computed here in closed form (uniform rods, COM at L/2, I = m L^2 / 12,
gravity along -y), independently of Pinocchio:

    T = 1/2 sum_i [ m_i |v_ci|^2 + I_i omega_i^2 ],    U = sum_i m_i g y_ci.

With tau = 0 and no damping, T + U is a first integral; with a constant torque, so is
T + U - tau . q (the work of a constant torque is tau . (q - q0)). The integration error
of a p-th order method makes the drift shrink like dt^p.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from redres_core import params as rparams
from redres_core.errors import ConfigError
from redres_core.integrator import INTEGRATORS, get_integrator
from redres_core.model import robot_from_params
from redres_core.sim import Plant

L = np.array([1.0, 1.0, 1.0])
MASS = np.array([10.0, 10.0, 10.0])
G = 9.81


def energy(q, v, gravity):
    th, om = np.cumsum(q), np.cumsum(v)
    kin = pot = 0.0
    px = py = vx = vy = 0.0          # position / velocity of the joint of link i
    for i in range(3):
        c, s = math.cos(th[i]), math.sin(th[i])
        cy = py + 0.5 * L[i] * s
        cvx, cvy = vx - 0.5 * L[i] * s * om[i], vy + 0.5 * L[i] * c * om[i]
        kin += 0.5 * MASS[i] * (cvx**2 + cvy**2) + 0.5 * (MASS[i] * L[i]**2 / 12) * om[i]**2
        if gravity:
            pot += MASS[i] * G * cy
        px, py = px + L[i] * c, py + L[i] * s
        vx, vy = vx - L[i] * s * om[i], vy + L[i] * c * om[i]
    return kin + pot


def make_robot(gravity):
    p = rparams.defaults()
    p["gravity"] = gravity
    return robot_from_params(p)


Q0 = np.array([0.3, -0.7, 1.1])
V0 = np.array([2.0, -3.0, 4.0])        # fast, tumbling motion: the error is visible


def drift(robot, name, dt, duration, gravity, tau=None):
    tau = np.zeros(3) if tau is None else tau
    step = get_integrator(name)
    q, v = Q0.copy(), V0.copy()
    e0 = energy(q, v, gravity) - tau @ q
    worst = 0.0
    for _ in range(round(duration / dt)):
        q, v = step(robot, q, v, tau, dt)
        worst = max(worst, abs(energy(q, v, gravity) - tau @ q - e0))
    return worst, e0, q, v


@pytest.mark.parametrize("gravity", [False, True], ids=["nog", "g"])
def test_rk4_energy_drift_bounded_and_fourth_order(gravity):
    robot = make_robot(gravity)
    d1, e0, _, _ = drift(robot, "rk4", 1e-3, 1.0, gravity)
    d2, _, _, _ = drift(robot, "rk4", 5e-4, 1.0, gravity)
    scale = energy(Q0, V0, False)                      # kinetic energy, ~66 J
    assert d1 < 1e-6 * scale
    # 4th order: halving dt divides the error by ~2^4 = 16; measured ~15.6-15.9
    assert d1 / d2 > 8.0, (d1, d2)
    assert d1 / d2 < 32.0, (d1, d2)


def test_rk4_energy_balance_with_constant_torque():
    """E - tau . q is conserved under a constant torque (work = tau . dq)."""
    robot = make_robot(True)
    tau = np.array([30.0, -12.0, 5.0])
    d1, _, q, _ = drift(robot, "rk4", 1e-3, 1.0, True, tau)
    d2, _, _, _ = drift(robot, "rk4", 5e-4, 1.0, True, tau)
    assert np.linalg.norm(q - Q0) > 0.5                # it did move
    assert d1 < 1e-6 * energy(Q0, V0, False)
    assert d1 / d2 > 8.0
    # and with the wrong balance (dropping the work term) it is far from conserved
    q, v = Q0.copy(), V0.copy()
    for _ in range(1000):
        q, v = get_integrator("rk4")(robot, q, v, tau, 1e-3)
    assert abs(energy(q, v, True) - energy(Q0, V0, True)) > 1e3 * d1


def test_euler_and_semi_implicit_euler_first_order():
    robot = make_robot(True)
    de1, *_ = drift(robot, "euler", 1e-3, 0.5, True)
    de2, *_ = drift(robot, "euler", 5e-4, 0.5, True)
    assert 1.5 < de1 / de2 < 2.6                      # first order: ~2x per halving
    ds1, *_ = drift(robot, "semi_implicit_euler", 1e-3, 0.5, True)
    ds2, *_ = drift(robot, "semi_implicit_euler", 5e-4, 0.5, True)
    assert 1.5 < ds1 / ds2 < 2.6
    dr, *_ = drift(robot, "rk4", 1e-3, 0.5, True)
    assert dr < 1e-4 * ds1


def test_rk4_state_convergence_order():
    """Global state error of RK4 shrinks ~16x per halving (reference: dt/8)."""
    robot = make_robot(True)
    tau = np.array([1.0, 2.0, -3.0])

    def run(dt, T=0.5):
        q, v = Q0.copy(), V0.copy()
        for _ in range(round(T / dt)):
            q, v = get_integrator("rk4")(robot, q, v, tau, dt)
        return np.concatenate([q, v])

    ref = run(1e-3 / 8)
    e1 = np.linalg.norm(run(4e-3) - ref)
    e2 = np.linalg.norm(run(2e-3) - ref)
    assert 12.0 < e1 / e2 < 20.0, (e1, e2)


def test_integrators_are_deterministic_and_pure():
    robot = make_robot(True)
    q, v, tau = Q0.copy(), V0.copy(), np.array([1.0, 0.0, -1.0])
    for name in INTEGRATORS:
        a = get_integrator(name)(robot, q, v, tau, 1e-3)
        b = get_integrator(name)(robot, q, v, tau, 1e-3)
        assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
        assert np.array_equal(q, Q0) and np.array_equal(v, V0)    # inputs untouched


def test_unknown_integrator():
    with pytest.raises(ConfigError) as err:
        get_integrator("leapfrog")
    assert err.value.name == "integrator"
    assert "leapfrog" in str(err.value)


def test_plant_saturates_and_advances_time():
    p = rparams.defaults()
    p["robot.effort_limits"] = [10.0, 20.0, 30.0]
    robot = robot_from_params(p)
    plant = Plant(robot, [0.1, 0.2, 0.3], 1e-3)
    clipped, sat = plant.saturate(np.array([15.0, -25.0, 5.0]))
    assert sat and np.array_equal(clipped, [10.0, -20.0, 5.0])
    clipped, sat = plant.saturate(np.array([1.0, -2.0, 3.0]))
    assert not sat and np.array_equal(clipped, [1.0, -2.0, 3.0])
    q0, v0 = plant.q.copy(), plant.v.copy()
    assert np.array_equal(v0, np.zeros(3))
    assert plant.step(np.array([100.0, 0.0, 0.0])) is True
    assert np.array_equal(plant.applied, [10.0, 0.0, 0.0])
    # the step is the integrator's step with the saturated torque
    qe, ve = get_integrator("rk4")(robot, q0, v0, np.array([10.0, 0.0, 0.0]), 1e-3)
    assert np.array_equal(plant.q, qe) and np.array_equal(plant.v, ve)
    assert plant.step_index == 1 and plant.t_ns == 1_000_000
    for _ in range(999):
        plant.step(np.zeros(3))
    assert plant.t_ns == 1_000_000_000                 # integer ns: no drift of the clock
