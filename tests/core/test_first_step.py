r"""The first step of a run: the reference at t = 0 starts the motion (issue 8, part 1).

Convention (docs/design.md, "Sampling the reference"): the plant holds the torque of step
i over [t_i, t_{i+1}), so the sample at t_i stands for that interval; t = 0 is the start of
the motion (s = 0, s' = 0, s'' = 6/T^2) and t = T is the hold (s = 1, s' = 0, s'' = 0).

* the first torque of ``redres sim config/linear.yaml -p gravity:=false -p damping:=false
  -p k:=2`` (in-process and in its bag) is the seed's law evaluated here with numpy, from
  :meth:`Robot.terms` at q0, v = 0 and :math:`\ddot r_d(0) = r'(0)\,6/T^2` written out;
* s'' at t = 0, T - dt and T, and the reference built from it, follow the convention on
  every scenario path (linear, circular, hold), in :meth:`Trajectory.sample` and in the
  rows the headless simulator recorded;
* on that run at k = 1 and k = 2 the largest |tau| is the one at t = 0 (the feed-forward
  of the first step; a step late, the PD's catch-up made a larger peak at 1 ms).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

import redres_bag as bagio
from redres_cli.cli import main
from redres_core import params as P
from redres_core.model import robot_from_params
from redres_core.sim import SimRun, run_headless
from redres_core.traj import trajectory_from_params

CONFIG = Path(__file__).resolve().parents[2] / "config"
LINEAR_NO_G = ("gravity:=false", "damping:=false")
_RUNS: dict[tuple[str, ...], SimRun] = {}


def run(scenario: str, *overrides: str) -> SimRun:
    """A headless run of a scenario file, once per session."""
    key = (scenario, *overrides)
    if key not in _RUNS:
        _RUNS[key] = run_headless(P.load_scenario(CONFIG / f"{scenario}.yaml", overrides))
    return _RUNS[key]


def seed_law_at_rest(params: dict, k: int) -> np.ndarray:
    r"""The seed's torque at q0, v = 0 on its linear path, written out with numpy.

    .. math::

        \tau = M J^{\#} (\ddot r - \dot J \dot q + J M^{-1} n)
               + M (I - J^{\#} J) M^{-1} \tau_0, \quad
        J^{\#} = M^{k-2} J^T (J M^{k-2} J^T)^{-1},

    :math:`\ddot r = \ddot r_d + K_D(\dot r_d - J\dot q) + K_P(r_d - f(q))` with
    :math:`r_d = f(q_0)`, :math:`\dot r_d = 0` and
    :math:`\ddot r_d = r'(0)\,\ddot s(0) = (\mathrm{end} - f(q_0))\,6/T^2`.
    """
    robot = robot_from_params(params)
    q0 = np.asarray(params["q0"], dtype=float)
    v = np.zeros(robot.nv)
    terms = robot.terms(q0, v)
    M, n, J, dJv, f_q = terms.M, terms.nle, terms.J, terms.dJv, terms.r  # noqa: N806
    T = float(params["duration"])  # noqa: N806
    start = robot.ee_position(q0)                    # the linear path starts at f(q0)
    end = np.asarray(params["linear.end"], dtype=float)
    rd, rd_dot = start, np.zeros(2)
    rd_ddot = (end - start) * 6.0 / T**2             # r'(0) s''(0), s'(0) = 0
    kp, kd = np.asarray(params["kp"]), np.asarray(params["kd"])
    r_ddot = rd_ddot + kd * (rd_dot - J @ v) + kp * (rd - f_q)
    W = np.linalg.matrix_power(M, k - 2)             # noqa: N806  M^(k-2); M^0 = I at k = 2
    J_sharp = W @ J.T @ np.linalg.inv(J @ W @ J.T)   # noqa: N806
    M_inv = np.linalg.inv(M)                         # noqa: N806
    tau0 = np.zeros(robot.nv)                        # damping off (and -M K v = 0 at v = 0)
    return (M @ J_sharp @ (r_ddot - dJv + J @ M_inv @ n)
            + M @ (np.eye(robot.nv) - J_sharp @ J) @ M_inv @ tau0)


# ----------------------------------------------------------------------------------
# (a) the first torque is the law with the t = 0 feed-forward
# ----------------------------------------------------------------------------------
def test_first_torque_of_the_cli_run_is_the_seed_law_with_the_feed_forward(tmp_path):
    """``redres sim config/linear.yaml -p gravity:=false -p damping:=false -p k:=2``."""
    bag = tmp_path / "bag"
    rc = main(["sim", str(CONFIG / "linear.yaml"), "-p", "gravity:=false", "-p",
               "damping:=false", "-p", "k:=2", "--out", str(bag)])
    assert rc == 0
    params = P.load_scenario(CONFIG / "linear.yaml", [*LINEAR_NO_G, "k:=2"])
    # the seed's scenario: q0 = (pi/6, pi/6, pi/6), end (2.5, 0), T = 5 s, no gravity
    assert np.allclose(params["q0"], [math.pi / 6] * 3, rtol=0, atol=1e-15)
    assert params["linear.end"] == [2.5, 0.0] and params["duration"] == 5.0
    assert params["gravity"] is False and params["damping"] is False
    expect = seed_law_at_rest(params, 2)
    # not the old, empty first step: a feed-forward of tens of N m (joint 1 ~ -25.5 N m)
    assert np.abs(expect).max() > 20.0
    scale = np.abs(expect).max()

    r = run("linear", *LINEAR_NO_G, "k:=2")
    assert r.t_ns[0] == 0
    np.testing.assert_allclose(r.tau[0], expect, rtol=0, atol=1e-12 * scale)

    data = bagio.read_bag(bag)
    first = int(np.argmin(data.torque.t_ns))
    assert data.torque.t_ns[first] == 0
    np.testing.assert_allclose(data.torque.effort[first], expect, rtol=0, atol=1e-12 * scale)
    assert np.array_equal(data.torque.effort[first], r.tau[0])   # the CLI is the core


def test_first_torque_at_k1_is_the_seed_law_with_the_feed_forward():
    """Same at k = 1, where J# = M^-1 J^T (J M^-1 J^T)^-1 is not the Euclidean one."""
    params = P.load_scenario(CONFIG / "linear.yaml", [*LINEAR_NO_G, "k:=1"])
    expect = seed_law_at_rest(params, 1)
    r = run("linear", *LINEAR_NO_G, "k:=1")
    scale = np.abs(expect).max()
    np.testing.assert_allclose(r.tau[0], expect, rtol=0, atol=1e-12 * scale)
    assert np.abs(expect - seed_law_at_rest(params, 2)).max() > 0.01   # k matters here


# ----------------------------------------------------------------------------------
# (b) s'' at t = 0, T - dt and T on every path
# ----------------------------------------------------------------------------------
def seed_timing(t: float, T: float) -> tuple[float, float, float]:  # noqa: N803
    """The seed's cubic (section 4.1) with the convention: rest before 0, hold from T."""
    if t < 0.0:
        return 0.0, 0.0, 0.0
    if t >= T:
        return 1.0, 0.0, 0.0
    return (3 * (t / T) ** 2 - 2 * (t / T) ** 3, 6 * t / T**2 - 6 * t**2 / T**3,
            6 / T**2 - 12 * t / T**3)


def seed_path(params: dict, s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """r(s), r'(s), r''(s) of the scenario's path, written out (seed 4.2, 4.3, 5)."""
    robot = robot_from_params(params)
    start = robot.ee_position(np.asarray(params["q0"], dtype=float))
    kind = params["path"]
    if kind == "linear":
        end = np.asarray(params["linear.end"], dtype=float)
        return start + s * (end - start), end - start, np.zeros(2)
    if kind == "circular":
        c, rho = np.asarray(params["circular.center"]), float(params["circular.radius"])
        w = 2 * math.pi * float(params["circular.turns"])
        phi = float(params["circular.phase"]) + w * s
        unit = np.array([math.cos(phi), math.sin(phi)])
        tangent = np.array([-math.sin(phi), math.cos(phi)])
        return c + rho * unit, rho * w * tangent, -rho * w * w * unit
    assert kind == "hold"
    return start, np.zeros(2), np.zeros(2)


@pytest.mark.parametrize("scenario", ["linear", "circular", "hold"])
def test_reference_at_0_T_minus_dt_and_T_follows_the_convention(scenario):
    overrides = ("settle:=0.003",)                   # three rows after T: the hold
    params = P.load_scenario(CONFIG / f"{scenario}.yaml", overrides)
    T, dt = float(params["duration"]), float(params["dt"])  # noqa: N806
    dt_ns, n = round(dt * 1e9), round(T / dt)
    traj = trajectory_from_params(params, robot_from_params(params))
    r = run(scenario, *overrides)
    assert len(r.t_ns) == n + 4 and r.t_ns[n] == n * dt_ns

    # the timing law itself: s'' = 6/T^2 at 0, the cubic at T - dt, 0 from T on
    assert traj.timing(0.0) == (0.0, 0.0, pytest.approx(6.0 / T**2, rel=1e-15))
    assert traj.timing(0.0)[2] > 0.0
    assert traj.timing(T - dt)[2] == pytest.approx(6 / T**2 - 12 * (T - dt) / T**3, rel=1e-9)
    assert traj.timing(T) == (1.0, 0.0, 0.0)
    assert traj.timing(-dt) == (0.0, 0.0, 0.0)

    for i in (0, 1, n - 1, n, n + 1, n + 3):
        t = r.t[i]
        s, sd, sdd = seed_timing(t, T)
        rs, d1, d2 = seed_path(params, s)
        expect_rd, expect_rd_dot = rs, d1 * sd
        expect_rd_ddot = d1 * sdd + d2 * sd * sd
        ref = traj.sample(t)
        for got in ((ref.rd, ref.rd_dot, ref.rd_ddot, ref.s, ref.sdot),
                    (r.rd[i], r.rd_dot[i], r.rd_ddot[i], r.s[i], r.sdot[i])):
            assert got[3] == pytest.approx(s, rel=1e-12, abs=1e-15), (scenario, i)
            assert got[4] == pytest.approx(sd, rel=1e-9, abs=1e-15), (scenario, i)
            np.testing.assert_allclose(got[0], expect_rd, rtol=0, atol=1e-13)
            np.testing.assert_allclose(got[1], expect_rd_dot, rtol=0, atol=1e-12)
            np.testing.assert_allclose(got[2], expect_rd_ddot, rtol=0, atol=1e-11)
        # the recorded row is the one sampling (Trajectory.sample at t_i), bit for bit
        assert np.array_equal(r.rd_ddot[i], ref.rd_ddot) and np.array_equal(r.rd[i], ref.rd)

    # the first moving row carries r'(0) 6/T^2 (+ nothing from r'' since s'(0) = 0)
    _, d1_0, _ = seed_path(params, 0.0)
    np.testing.assert_allclose(r.rd_ddot[0], d1_0 * 6.0 / T**2, rtol=0, atol=1e-13)
    if scenario != "hold":
        assert np.linalg.norm(r.rd_ddot[0]) > 0.1            # the motion starts at t = 0
    # from T on, the reference holds at r(1), still
    assert np.all(r.rd_dot[n:] == 0.0) and np.all(r.rd_ddot[n:] == 0.0)
    assert np.all(r.s[n:] == 1.0)


# ----------------------------------------------------------------------------------
# (c) the first step is the run's peak at k = 1, 2
# ----------------------------------------------------------------------------------
@pytest.mark.parametrize("k", [1, 2])
def test_largest_torque_of_the_linear_run_is_the_first(k):
    r = run("linear", *LINEAR_NO_G, f"k:={k}")
    assert not r.diverged and r.t[-1] == pytest.approx(5.0)
    peak_per_row = np.abs(r.tau).max(axis=1)
    assert int(np.argmax(peak_per_row)) == 0, (k, r.t[int(np.argmax(peak_per_row))])
    assert peak_per_row[0] > peak_per_row[1:].max()           # strictly: no tie at 1 ms
    assert r.summary()["max_abs_tau"] == peak_per_row[0]
