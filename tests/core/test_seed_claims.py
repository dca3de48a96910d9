"""The seed's qualitative claims, reproduced by the headless simulator (redres_core.sim).

Checked on run metrics and physical properties, never on numbers copied from a run:

* section 4.2.1 (linear path, no gravity, no damping): k = 1 and k = 2 keep the torques
  within tens of N m, k = 0 and k = -1 need torques an order of magnitude larger;
* section 5 (hold against gravity): without the null-space damping the arm keeps moving
  in its self-motion; with it the joint velocity decays;
* the run is deterministic, and its recorded torques are exactly the law evaluated on
  its recorded state and reference, its states exactly the plant's integration.
"""

from __future__ import annotations

from dataclasses import fields
from pathlib import Path

import numpy as np
import pytest

from redres_core import params as P
from redres_core.integrator import get_integrator
from redres_core.law import Controller, LawConfig, Reference
from redres_core.model import robot_from_params
from redres_core.sim import SimRun, run_headless

CONFIG = Path(__file__).resolve().parents[2] / "config"
_RUNS: dict[tuple, SimRun] = {}


def run(scenario: str, *overrides: str) -> SimRun:
    """Run (once per session) a scenario file with overrides."""
    key = (scenario, *overrides)
    if key not in _RUNS:
        _RUNS[key] = run_headless(P.load_scenario(CONFIG / f"{scenario}.yaml", overrides))
    return _RUNS[key]


def linear_nogravity(k: float) -> SimRun:
    return run("linear", "gravity:=false", "damping:=false", f"k:={k}")


# ----------------------------------------------------------------------------------
# section 4.2.1: linear path, no gravity, no damping
# ----------------------------------------------------------------------------------
def test_linear_no_gravity_k1_k2_small_torques():
    for k in (1.0, 2.0):
        r = linear_nogravity(k)
        s = r.summary()
        assert not s["diverged"] and s["t_end"] == pytest.approx(5.0)
        assert s["max_abs_tau"] < 100.0, (k, s["max_abs_tau"])
        # and they track the path (the PD with K_P = 400, K_D = 40 keeps up)
        assert s["max_task_error"] < 1e-3
        assert s["final_task_error"] < 1e-4
        # the end point is reached: f(q(T)) = (2.5, 0)
        assert np.allclose(r.r[-1], [2.5, 0.0], atol=1e-4)


def test_linear_no_gravity_k0_km1_torques_explode():
    ref = linear_nogravity(2.0).summary()["max_abs_tau"]
    for k in (0.0, -1.0):
        s = linear_nogravity(k).summary()
        assert s["max_abs_tau"] > 10.0 * ref, (k, s["max_abs_tau"], ref)
    # and k = -1 is worse than k = 0 (the seed's ranking: k = -1 the worst)
    assert (linear_nogravity(-1.0).summary()["max_abs_tau"]
            > linear_nogravity(0.0).summary()["max_abs_tau"])


def test_summary_metrics_are_the_arrays_metrics():
    r = linear_nogravity(2.0)
    s = r.summary()
    assert s["max_abs_tau"] == np.abs(r.tau).max()
    assert s["rms_tau"] == pytest.approx(np.sqrt(np.mean(np.sum(r.tau**2, axis=1))),
                                         rel=1e-12)
    assert s["max_task_error"] == r.task_error.max()
    assert s["max_abs_qdot"] == np.abs(r.v).max()
    assert s["steps"] == len(r.t_ns) - 1 == 5000
    effort = np.sum(np.sum(r.tau[:-1] ** 2, axis=1) * np.diff(r.t))
    assert s["effort"] == pytest.approx(effort, rel=1e-12)
    # task error column is ||r_d - f(q)||
    assert np.allclose(r.task_error, np.linalg.norm(r.rd - r.r, axis=1), rtol=1e-12,
                       atol=1e-15)


# ----------------------------------------------------------------------------------
# section 5: hold the end effector against gravity; the null-space damping
# ----------------------------------------------------------------------------------
def speed_stats(r: SimRun):
    speed = np.linalg.norm(r.v, axis=1)
    t = r.t
    return speed, speed.max(), speed[t >= t[-1] - 0.5].max(), speed[t >= t[-1] - 1.0]


def test_hold_with_damping_self_motion_decays():
    r = run("hold", "damping:=true")
    assert not r.diverged
    speed, peak, last_half, _ = speed_stats(r)
    assert peak > 0.1                                   # there is a transient
    assert last_half < 0.2 * peak, (last_half, peak)
    assert last_half < 0.15                             # rad/s
    # decaying: the speed over each later second is below the one before
    t = r.t
    per_second = [speed[(t >= a) & (t < a + 1.0)].max() for a in (1.0, 2.0, 3.0, 4.0)]
    assert all(b < a for a, b in zip(per_second, per_second[1:])), per_second
    # while the task is held
    assert r.summary()["max_task_error"] < 1e-3


def test_hold_without_damping_self_motion_persists():
    damped = run("hold", "damping:=true")
    r = run("hold", "damping:=false")
    assert not r.diverged
    speed, peak, _, last_second = speed_stats(r)
    assert last_second.max() > 0.5 * peak, (last_second.max(), peak)
    assert last_second.mean() > 0.2 * peak
    # an order of magnitude more motion at the end than with damping
    _, _, damped_last_half, _ = speed_stats(damped)
    assert last_second.max() > 10.0 * damped_last_half
    # the end effector is still held: the motion is self-motion, in the null space of J
    assert r.summary()["max_task_error"] < 1e-2
    robot = robot_from_params(r.params)
    late = np.flatnonzero(r.t >= r.t[-1] - 1.0)[::50]
    for i in late:
        J = robot.jacobian(r.q[i])
        assert np.linalg.norm(J @ r.v[i]) < 0.05 * np.linalg.norm(r.v[i]) + 1e-3


# ----------------------------------------------------------------------------------
# determinism and offline reproduction
# ----------------------------------------------------------------------------------
SHORT = ("circular", "duration:=1.0", "settle:=0.2", "k:=1")


def test_headless_run_is_deterministic():
    a = run_headless(P.load_scenario(CONFIG / "circular.yaml", SHORT[1:]))
    b = run_headless(P.load_scenario(CONFIG / "circular.yaml", SHORT[1:]))
    assert not a.diverged
    for f in fields(SimRun):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if f.name == "wall_s":
            continue
        if isinstance(x, np.ndarray):
            assert x.dtype == y.dtype and x.shape == y.shape, f.name
            assert np.array_equal(x, y, equal_nan=x.dtype.kind == "f"), f.name
            # bit-identical, not merely equal (e.g. -0.0 vs 0.0)
            assert x.tobytes() == y.tobytes(), f.name
        else:
            assert x == y, f.name


def test_recorded_torques_are_the_law_on_the_recorded_state():
    r = run(*SHORT)
    assert not r.diverged and len(r.t_ns) == 1201
    params = r.params
    controller = Controller(robot_from_params(params), LawConfig.from_params(params))
    for i in range(len(r.t_ns)):
        ref = Reference(rd=r.rd[i], rd_dot=r.rd_dot[i], rd_ddot=r.rd_ddot[i], s=r.s[i],
                        sdot=r.sdot[i])
        out = controller.step(r.q[i], r.v[i], ref)
        assert np.array_equal(out.tau, r.tau[i]), i
        assert np.array_equal(out.rdd_cmd, r.rdd_cmd[i]), i
        assert out.cond == r.cond[i] and out.task_error == r.task_error[i]


def test_recorded_states_are_the_plant_integration():
    r = run(*SHORT)
    robot = robot_from_params(r.params)
    step = get_integrator(str(r.params["integrator"]))
    assert np.array_equal(r.q[0], r.params["q0"]) and np.all(r.v[0] == 0.0)
    assert np.all(r.applied[0] == 0.0)
    dt = float(r.params["dt"])
    for i in range(len(r.t_ns) - 1):
        q, v = step(robot, r.q[i], r.v[i], r.tau[i], dt)
        assert np.array_equal(q, r.q[i + 1]) and np.array_equal(v, r.v[i + 1]), i
        assert np.array_equal(r.applied[i + 1], r.tau[i])
    assert np.array_equal(np.diff(r.t_ns), np.full(len(r.t_ns) - 1, 1_000_000))


def test_recorded_reference_is_the_trajectory():
    """Reference rows: the circle of the scenario on the cubic law of T = 1 s."""
    r = run(*SHORT)
    center = np.array(r.params["circular.center"])
    radius = float(r.params["circular.radius"])
    assert np.allclose(np.linalg.norm(r.rd - center, axis=1), radius, rtol=0, atol=1e-14)
    assert np.allclose(r.rd[0], [2.0, 1.0], atol=1e-14)
    after = r.t > 1.0 + 1e-12
    assert after.any()
    assert np.all(r.rd_dot[after] == 0.0) and np.all(r.rd_ddot[after] == 0.0)
    assert np.allclose(r.rd[after], [2.0, 1.0], atol=1e-13)
    # and the arm follows the circle closely (k = 1, gravity on, damping on)
    assert r.summary()["max_task_error"] < 1e-2
