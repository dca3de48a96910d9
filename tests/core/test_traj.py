r"""Timing law and paths (redres_core.traj): boundary conditions and derivatives.

Derivatives are checked against central finite differences of the lower-order quantity
over t, so a wrong chain rule (e.g. the seed's printed circle formula, which drops the
r''(s) s'^2 term) fails.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from redres_core import params as rparams
from redres_core.errors import ConfigError
from redres_core.model import robot_from_params
from redres_core.topics import ns_to_s
from redres_core.traj import (
    CircularPath,
    CubicTiming,
    HoldPath,
    LinearPath,
    Trajectory,
    path_from_params,
    trajectory_from_params,
)

CONFIG = Path(__file__).resolve().parents[2] / "config"


def fd(fun, t, h):
    return (np.asarray(fun(t + h)) - np.asarray(fun(t - h))) / (2.0 * h)


# ----------------------------------------------------------------------------------
# cubic timing law
# ----------------------------------------------------------------------------------
@pytest.mark.parametrize("T", [5.0, 0.7, 13.0])
def test_cubic_timing_boundary_conditions(T):
    timing = CubicTiming(T)
    s0, sd0, _ = timing(0.0)
    s1, sd1, _ = timing(T)
    assert (s0, sd0) == (0.0, 0.0)
    assert s1 == 1.0 and sd1 == 0.0
    # continuity of s and s' at both ends (limits from inside the interval)
    eps = 1e-9 * T
    assert timing(eps)[0] == pytest.approx(0.0, abs=1e-15)
    assert timing(T - eps)[0] == pytest.approx(1.0, abs=1e-15)
    assert timing(eps)[1] == pytest.approx(0.0, abs=1e-8 / T)
    assert timing(T - eps)[1] == pytest.approx(0.0, abs=1e-8 / T)
    # symmetry of a rest-to-rest cubic: s(T - t) = 1 - s(t), s'(T - t) = s'(t) on [0, T],
    # s''(T - t) = -s''(t) inside (0, T) only: at the ends s'' follows the sampling
    # convention (test_cubic_timing_sampling_convention_at_the_ends)
    for t in np.linspace(0.0, T, 23):
        a, b = timing(t), timing(T - t)
        assert a[0] + b[0] == pytest.approx(1.0, abs=1e-14)
        assert a[1] == pytest.approx(b[1], abs=1e-13 / T)
    for t in np.linspace(0.0, T, 23)[1:-1]:
        assert timing(t)[2] == pytest.approx(-timing(T - t)[2], abs=1e-12 / T**2)
    # monotone, within [0, 1]
    ss = [timing(t)[0] for t in np.linspace(0.0, T, 101)]
    assert np.all(np.diff(ss) > 0.0) and min(ss) >= 0.0 and max(ss) <= 1.0
    # peak speed at mid-time, equal to 1.5 / T (average speed 1/T, cubic profile)
    assert timing(T / 2)[1] == pytest.approx(1.5 / T, rel=1e-14)


@pytest.mark.parametrize("T", [5.0, 0.7])
def test_cubic_timing_derivatives_by_finite_differences(T):
    timing = CubicTiming(T)
    h = 1e-6 * T
    for t in np.linspace(0.02 * T, 0.98 * T, 37):
        s_fd = fd(lambda x: timing(x)[0], t, h)
        sd_fd = fd(lambda x: timing(x)[1], t, h)
        s, sd, sdd = timing(t)
        assert sd == pytest.approx(s_fd, rel=1e-7, abs=1e-9 / T)
        assert sdd == pytest.approx(sd_fd, rel=1e-7, abs=1e-8 / T**2)
    # s'' is continuous inside (0, T): compare the two sides at a few interior points
    for t in (0.25 * T, 0.5 * T, 0.75 * T):
        assert timing(t - 1e-9)[2] == pytest.approx(timing(t + 1e-9)[2], abs=1e-6 / T**2)
    # s'' jumps at the rest ends, as any rest-to-rest cubic must (it is not a quintic):
    # its one-sided limit equals the one-sided difference quotient of s'
    hh = 1e-7 * T
    assert timing(hh / 2)[2] == pytest.approx((timing(hh)[1] - timing(0.0)[1]) / hh,
                                              rel=1e-5)
    assert timing(T - hh / 2)[2] == pytest.approx((timing(T)[1] - timing(T - hh)[1]) / hh,
                                                  rel=1e-5)
    # and the integral of s' over [0, T] is 1 (Simpson, exact for this quadratic)
    ts = np.linspace(0.0, T, 201)
    sd = np.array([timing(t)[1] for t in ts])
    simpson = (ts[1] - ts[0]) / 3 * (sd[0] + 4 * sd[1:-1:2].sum() + 2 * sd[2:-1:2].sum()
                                     + sd[-1])
    assert simpson == pytest.approx(1.0, rel=1e-12)


def test_timing_before_zero_and_after_T():
    timing = CubicTiming(2.0)
    assert timing(-1.0) == (0.0, 0.0, 0.0)
    assert timing(-1e-3) == (0.0, 0.0, 0.0)
    assert timing(-5e-324) == (0.0, 0.0, 0.0)        # any time before 0 rests
    assert timing(2.0 + 1e-12) == (1.0, 0.0, 0.0)
    assert timing(100.0) == (1.0, 0.0, 0.0)


@pytest.mark.parametrize("T", [5.0, 0.7, 13.0])
@pytest.mark.parametrize("dt", [1e-3, 2.5e-4])
def test_cubic_timing_sampling_convention_at_the_ends(T, dt):
    """docs/design.md, "Sampling the reference": the sample at t_i holds on [t_i, t_i+1),
    so t = 0 starts the motion (s'' = 6/T^2) and t = T is the hold (s'' = 0).

    The values are the seed's expressions (section 4.1) written out here:
    s = 3 (t/T)^2 - 2 (t/T)^3, s' = 6 t/T^2 - 6 t^2/T^3, s'' = 6/T^2 - 12 t/T^3.
    """
    timing = CubicTiming(T)
    s0, sd0, sdd0 = timing(0.0)
    assert (s0, sd0) == (0.0, 0.0)
    assert sdd0 == pytest.approx(6.0 / T**2, rel=1e-15)          # not 0: the motion starts
    assert timing(T) == (1.0, 0.0, 0.0)                            # the hold
    t = T - dt                                                     # the last moving step
    s, sd, sdd = timing(t)
    assert s == pytest.approx(3 * (t / T) ** 2 - 2 * (t / T) ** 3, rel=1e-14)
    assert sd == pytest.approx(6 * t / T**2 - 6 * t**2 / T**3, rel=1e-9)
    assert sdd == pytest.approx(6 / T**2 - 12 * t / T**3, rel=1e-12)
    assert sdd < 0.0 and sd > 0.0
    # on the step grid t_i = i dt_ns * 1e-9 (docs/design.md, Time; N dt = T): rows
    # 0 .. N-1 move, row N and later hold
    dt_ns, n = round(dt * 1e9), round(T / dt)
    grid = [ns_to_s(i * dt_ns) for i in range(n + 3)]
    sdd_rows = np.array([timing(ti)[2] for ti in grid])
    expect = np.array([6 / T**2 - 12 * ti / T**3 if i < n else 0.0
                       for i, ti in enumerate(grid)])
    np.testing.assert_allclose(sdd_rows, expect, rtol=1e-9, atol=1e-12 / T**2)
    assert sdd_rows[0] == pytest.approx(6.0 / T**2, rel=1e-15)
    assert np.all(sdd_rows[n:] == 0.0)


# ----------------------------------------------------------------------------------
# paths along the timing law
# ----------------------------------------------------------------------------------
PATHS = {
    "linear": LinearPath(start=np.array([1.3660254, 2.3660254]), end=np.array([2.5, 0.0])),
    "circular": CircularPath(center=np.array([1.5, 1.0]), radius=0.5),
    "circular_2turns_cw_phase": CircularPath(center=np.array([-0.3, 0.8]), radius=0.7,
                                             turns=-2.0, phase=0.9),
    "hold": HoldPath(point=np.array([1.3660254, 2.3660254])),
}


@pytest.mark.parametrize("name", list(PATHS))
@pytest.mark.parametrize("T", [5.0, 1.3])
def test_reference_derivatives_by_finite_differences(name, T):
    traj = Trajectory(path=PATHS[name], timing=CubicTiming(T))
    h = 1e-6
    for t in np.linspace(0.01 * T, 0.99 * T, 41):
        ref = traj.sample(t)
        rd_dot_fd = fd(lambda x: traj.sample(x).rd, t, h)
        rd_ddot_fd = fd(lambda x: traj.sample(x).rd_dot, t, h)
        scale1 = max(1.0, np.linalg.norm(ref.rd_dot))
        scale2 = max(1.0, np.linalg.norm(ref.rd_ddot))
        assert np.linalg.norm(ref.rd_dot - rd_dot_fd) < 1e-7 * scale1
        assert np.linalg.norm(ref.rd_ddot - rd_ddot_fd) < 1e-6 * scale2
        s, sd, _ = traj.timing(t)
        assert ref.s == s and ref.sdot == sd


def test_circle_acceleration_includes_the_centripetal_term():
    """The seed prints r'' = r''(s) s''; the right one is r'(s) s'' + r''(s) s'^2.
    The s'^2 term is large mid-path, so the finite-difference test above can tell."""
    path = PATHS["circular"]
    traj = Trajectory(path=path, timing=CubicTiming(5.0))
    t = 2.5                                    # s'' = 0 at mid-time: only s'^2 is left
    ref = traj.sample(t)
    s, sd, sdd = traj.timing(t)
    assert sdd == pytest.approx(0.0, abs=1e-15)
    # centripetal: |r''| = rho (2 pi n s')^2 pointing to the centre
    w = 2 * math.pi * sd
    assert np.linalg.norm(ref.rd_ddot) == pytest.approx(0.5 * w * w, rel=1e-12)
    to_centre = path.center - ref.rd
    cosang = ref.rd_ddot @ to_centre / (np.linalg.norm(ref.rd_ddot) * np.linalg.norm(to_centre))
    assert cosang == pytest.approx(1.0, abs=1e-12)
    # and the seed's printed formula would be far off there
    seed_formula = path.ddr(s) * sdd
    assert np.linalg.norm(ref.rd_ddot - seed_formula) > 0.1


@pytest.mark.parametrize("name", list(PATHS))
def test_path_derivatives_in_s(name):
    path = PATHS[name]
    h = 1e-6
    for s in np.linspace(0.0, 1.0, 21):
        assert np.allclose(path.dr(s), fd(path.r, s, h), rtol=0, atol=1e-7)
        assert np.allclose(path.ddr(s), fd(path.dr, s, h), rtol=0, atol=1e-6)


def test_circle_geometry():
    path = PATHS["circular_2turns_cw_phase"]
    for s in np.linspace(0.0, 1.0, 17):
        assert np.linalg.norm(path.r(s) - path.center) == pytest.approx(0.7, rel=1e-14)
    start = path.center + 0.7 * np.array([math.cos(0.9), math.sin(0.9)])
    assert np.allclose(path.r(0.0), start, atol=1e-15)
    assert np.allclose(path.r(1.0), start, atol=1e-13)       # whole turns: closed
    assert np.allclose(path.r(0.5), start, atol=1e-13)       # 2 turns: back at s = 1/2
    # clockwise: the angular momentum (r - c) x r' is negative
    d = path.r(0.1) - path.center
    assert d[0] * path.dr(0.1)[1] - d[1] * path.dr(0.1)[0] < 0.0


@pytest.mark.parametrize("name", list(PATHS))
def test_reference_holds_still_after_T_and_before_zero(name):
    path = PATHS[name]
    T = 2.0
    traj = Trajectory(path=path, timing=CubicTiming(T))
    end = path.r(1.0)
    for t in (T, T + 1e-9, T + 0.5, 10 * T):
        ref = traj.sample(t)
        assert np.array_equal(ref.rd, end)
        assert np.all(ref.rd_dot == 0.0) and np.all(ref.rd_ddot == 0.0)
        assert ref.s == 1.0 and ref.sdot == 0.0
    ref = traj.sample(-0.5)
    assert np.array_equal(ref.rd, path.r(0.0))
    assert np.all(ref.rd_dot == 0.0) and np.all(ref.rd_ddot == 0.0)
    # continuity of r_d and r'_d across T
    a, b = traj.sample(T - 1e-9), traj.sample(T)
    assert np.linalg.norm(a.rd - b.rd) < 1e-8
    assert np.linalg.norm(a.rd_dot - b.rd_dot) < 1e-6


def test_linear_path_is_a_straight_segment():
    path = PATHS["linear"]
    traj = Trajectory(path=path, timing=CubicTiming(5.0))
    direction = (path.end - path.start) / np.linalg.norm(path.end - path.start)
    for t in np.linspace(0.0, 5.0, 26):
        ref = traj.sample(t)
        off = ref.rd - path.start
        # on the segment, and velocity/acceleration parallel to it
        assert abs(off[0] * direction[1] - off[1] * direction[0]) < 1e-14
        for vec in (ref.rd_dot, ref.rd_ddot):
            assert abs(vec[0] * direction[1] - vec[1] * direction[0]) < 1e-13


# ----------------------------------------------------------------------------------
# scenario paths start where the arm is
# ----------------------------------------------------------------------------------
def test_scenario_start_points():
    linear = rparams.load_scenario(CONFIG / "linear.yaml")
    robot = robot_from_params(linear)
    traj = trajectory_from_params(linear, robot)
    expect = np.array([(1 + math.sqrt(3)) / 2, (3 + math.sqrt(3)) / 2])   # (1.3660, 2.3660)
    assert np.allclose(traj.sample(0.0).rd, expect, atol=1e-14)
    assert np.allclose(traj.sample(0.0).rd, [1.3660, 2.3660], atol=5e-5)
    assert np.allclose(traj.sample(linear["duration"]).rd, [2.5, 0.0], atol=1e-15)
    assert isinstance(traj.path, LinearPath)

    circular = rparams.load_scenario(CONFIG / "circular.yaml")
    robot = robot_from_params(circular)
    traj = trajectory_from_params(circular, robot)
    assert isinstance(traj.path, CircularPath)
    q0 = np.array(circular["q0"])
    assert np.allclose(q0, [0.0, 0.0, math.pi / 2], atol=1e-15)
    assert np.allclose(robot.ee_position(q0), [2.0, 1.0], atol=1e-14)
    assert np.allclose(traj.sample(0.0).rd, [2.0, 1.0], atol=1e-14)
    assert np.allclose(traj.sample(circular["duration"]).rd, [2.0, 1.0], atol=1e-13)

    hold = rparams.load_scenario(CONFIG / "hold.yaml")
    robot = robot_from_params(hold)
    traj = trajectory_from_params(hold, robot)
    assert isinstance(traj.path, HoldPath)
    for t in (0.0, 1.0, hold["duration"]):
        ref = traj.sample(t)
        assert np.allclose(ref.rd, expect, atol=1e-14)
        assert np.all(ref.rd_dot == 0.0) and np.all(ref.rd_ddot == 0.0)


def test_path_follows_q0_and_rejects_unknown_kind():
    p = rparams.defaults()
    p["q0"] = [0.2, -0.4, 1.0]
    robot = robot_from_params(p)
    path = path_from_params(p, robot)
    th = np.cumsum(p["q0"])
    assert np.allclose(path.r(0.0), [np.cos(th).sum(), np.sin(th).sum()], atol=1e-14)
    p["path"] = "spiral"
    with pytest.raises(ConfigError) as err:
        path_from_params(p, robot)
    assert err.value.name == "path"
