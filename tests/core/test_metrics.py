r"""Run metrics (redres_core.metrics.summarize) against their formulas on hand-made data.

Every expected value is computed here from the docstring's definitions, with explicit loops
over the samples and joints, on arrays whose extremes sit where a wrong index or axis would
miss them (the torque peak on joint 2 or 3, a negative peak, the largest task error not the
last, uneven time steps):

.. math::

    \mathrm{max\_abs\_tau} = \max_{i, j} |\tau_{ij}|,\quad
    \mathrm{rms\_tau} = \sqrt{\tfrac{1}{N+1}\textstyle\sum_i \|\tau_i\|^2},\quad
    \mathrm{effort} = \textstyle\sum_{i<N} \|\tau_i\|^2 (t_{i+1} - t_i)

over the samples whose torque is finite (a diverged run's last sample may not be).
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from pathlib import Path

import numpy as np
import pytest

from redres_core import params as rparams
from redres_core.metrics import METRIC_KEYS, null_space_speed, summarize
from redres_core.sim import run_headless

CONFIG = Path(__file__).resolve().parents[2] / "config"

# 4 samples, uneven steps [s]
T = np.array([0.0, 0.001, 0.003, 0.006])
# torques [N m]: the peak |tau| is -57.5 on joint 2 (row 2); joint 1 never above 12
TAU = np.array([[3.0, -4.0, 1.0],
                [12.0, 20.0, -2.0],
                [-7.0, -57.5, 30.0],
                [1.0, 2.0, 2.0]])
TASK_ERROR = np.array([1e-4, 3e-3, 2e-3, 5e-4])        # max at row 1, final 5e-4 [m]
V = np.array([[0.0, 0.0, 0.0],
              [0.1, -0.2, 0.4],
              [0.3, 0.1, -2.5],                          # max |qdot| on joint 3, negative
              [0.2, 0.0, 1.0]])
COND = np.array([10.0, 4.0e3, 250.0, 9.0])


def sq_norm(row) -> float:
    return sum(float(x) * float(x) for x in row)


def expected(t, tau, task_error, v, cond, diverged):
    finite = [i for i in range(len(t)) if all(math.isfinite(x) for x in tau[i])]
    return {
        "max_abs_tau": max(abs(float(tau[i][j])) for i in finite for j in range(tau.shape[1])),
        "rms_tau": math.sqrt(sum(sq_norm(tau[i]) for i in finite) / len(finite)),
        "max_task_error": max(float(e) for e in task_error),
        "final_task_error": float(task_error[len(t) - 1]),
        "max_abs_qdot": max(abs(float(x)) for row in v for x in row),
        "max_cond": max(float(c) for c in cond),
        "effort": sum(sq_norm(tau[i]) * (t[i + 1] - t[i]) for i in range(len(t) - 1)),
        "diverged": diverged,
        "t_end": float(t[-1]),
        "steps": len(t) - 1,
    }


def test_each_metric_is_its_formula():
    got = summarize(T, TAU, TASK_ERROR, V, COND, diverged=False)
    want = expected(T, TAU, TASK_ERROR, V, COND, False)
    assert set(got) == set(METRIC_KEYS) == set(want)
    for key in METRIC_KEYS:
        assert got[key] == pytest.approx(want[key], rel=1e-14, abs=0.0), key
    # the figures the formulas give for these arrays, written out
    assert got["max_abs_tau"] == 57.5                     # joint 2, not joint 1's 12
    assert got["max_abs_qdot"] == 2.5                     # joint 3, negative
    assert got["max_task_error"] == 3e-3 and got["final_task_error"] == 5e-4
    assert got["max_cond"] == 4.0e3
    assert got["rms_tau"] == pytest.approx(math.sqrt((26 + 548 + 4255.25 + 9) / 4), rel=1e-15)
    assert got["effort"] == pytest.approx(26 * 0.001 + 548 * 0.002 + 4255.25 * 0.003,
                                          rel=1e-14)
    assert got["t_end"] == 0.006 and got["steps"] == 3 and got["diverged"] is False
    assert type(got["steps"]) is int and type(got["diverged"]) is bool


@pytest.mark.parametrize("joint", [0, 1, 2])
def test_max_abs_tau_and_qdot_find_the_peak_on_any_joint(joint):
    tau = np.ones((5, 3))
    tau[3, joint] = -99.0
    v = np.zeros((5, 3))
    v[2, joint] = 7.0
    got = summarize(np.arange(5) * 1e-3, tau, np.zeros(5), v, np.ones(5), diverged=False)
    assert got["max_abs_tau"] == 99.0 and got["max_abs_qdot"] == 7.0


def test_a_diverged_run_with_a_non_finite_last_torque():
    """The run stops on a non-finite torque: its row counts in no torque metric."""
    tau = TAU.copy()
    tau[-1] = [np.nan, np.inf, 1.0]
    got = summarize(T, tau, TASK_ERROR, V, COND, diverged=True)
    want = expected(T, tau, TASK_ERROR, V, COND, True)
    for key in METRIC_KEYS:
        assert got[key] == pytest.approx(want[key], rel=1e-14, abs=0.0), key
    assert got["max_abs_tau"] == 57.5
    assert got["rms_tau"] == pytest.approx(math.sqrt((26 + 548 + 4255.25) / 3), rel=1e-15)
    assert got["diverged"] is True


def test_a_non_finite_row_is_left_out_of_the_peak_but_not_the_task_metrics():
    tau = TAU.copy()
    tau[1] = [np.nan, 1e9, 0.0]                  # 1e9 is in a non-finite row: not a peak
    got = summarize(T, tau, TASK_ERROR, V, COND, diverged=True)
    assert got["max_abs_tau"] == 57.5
    assert got["rms_tau"] == pytest.approx(math.sqrt((26 + 4255.25 + 9) / 3), rel=1e-15)
    assert got["max_task_error"] == 3e-3


def test_one_two_and_no_sample():
    """Short runs: no step has no effort; empty metrics are NaN, without a warning."""
    two = summarize(np.array([0.0, 0.002]), np.array([[3.0, 4.0, 0.0], [1.0, 0.0, 0.0]]),
                    np.array([0.1, 0.2]), np.zeros((2, 3)), np.ones(2), diverged=False)
    assert two["effort"] == pytest.approx(25.0 * 0.002, rel=1e-15) and two["steps"] == 1
    one = summarize(np.array([0.0]), np.array([[3.0, 4.0, 0.0]]), np.array([0.25]),
                    np.array([[0.0, -1.0, 0.0]]), np.array([2.0]), diverged=False)
    assert one["effort"] == 0.0 and one["steps"] == 0 and one["t_end"] == 0.0
    assert one["rms_tau"] == 5.0 and one["max_abs_tau"] == 4.0
    assert one["final_task_error"] == 0.25 == one["max_task_error"]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        none = summarize(np.zeros(0), np.zeros((0, 3)), np.zeros(0), np.zeros((0, 3)),
                         np.zeros(0), diverged=True)
    assert none["steps"] == 0 and none["t_end"] == 0.0 and none["effort"] == 0.0
    for key in ("max_abs_tau", "rms_tau", "max_task_error", "final_task_error",
                "max_abs_qdot", "max_cond"):
        assert math.isnan(none[key]), key
    assert none["diverged"] is True


def test_simrun_summary_is_summarize_of_its_arrays_plus_wall_time_and_rtf():
    """A short headless hold against gravity (torques on every joint, the arm moving)
    against the formulas."""
    prm = rparams.load_scenario(CONFIG / "hold.yaml", ["duration:=0.05"])
    run = run_headless(prm)
    s = run.summary()
    want = expected(run.t, run.tau, run.task_error, run.v, run.cond, run.diverged)
    for key in METRIC_KEYS:
        assert s[key] == pytest.approx(want[key], rel=1e-12, abs=0.0), key
    assert s["steps"] == 50 and not s["diverged"]
    assert s["wall_s"] == run.wall_s > 0.0
    assert s["rtf"] == pytest.approx(0.05 / run.wall_s, rel=1e-12)
    # q and v differ here: the joint-speed metric is over v
    assert s["max_abs_qdot"] == np.abs(run.v).max() != np.abs(run.q).max()
    assert dataclasses.replace(run, wall_s=0.0).summary()["rtf"] == math.inf


def test_null_space_speed_is_the_self_motion_speed():
    J = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    assert null_space_speed(J, np.array([1.0, 2.0, 3.0])) == pytest.approx(3.0, rel=1e-15)
    rng = np.random.default_rng(5)
    for _ in range(10):
        J = rng.normal(size=(2, 3))
        v = rng.normal(size=3)
        n = np.cross(J[0], J[1])                   # null(J) of a 2 x 3 Jacobian
        assert null_space_speed(J, v) == pytest.approx(abs(n @ v) / np.linalg.norm(n),
                                                       rel=1e-12)
        assert null_space_speed(J, n) == pytest.approx(np.linalg.norm(n), rel=1e-12)
        assert null_space_speed(J, J.T @ rng.normal(size=2)) < 1e-12
