r"""More tests against mutants of the core that the suite survived (issue 8, part 7).

Written against the survivors of the ``scripts/mutation.sh`` run listed in
docs/notes/issue8-mutation.md; each compares the code with something written here: the
exact text a reader gets (verdict reasons, the summary's keys), a formula or a boundary
written out, a plant interrupted by hand.
"""

from __future__ import annotations

import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from redres_core import _kernels, exact, sim
from redres_core import params as rparams
from redres_core.errors import ConfigError
from redres_core.integrator import get_integrator
from redres_core.law import Controller, LawConfig
from redres_core.model import robot_from_params
from redres_core.traj import trajectory_from_params
from redres_core.verdict import RunFacts, judge, verdict_fields

CONFIG = Path(__file__).resolve().parents[2] / "config"


def facts(**kw: object) -> RunFacts:
    base: dict[str, object] = {"mode": "lockstep", "steps_planned": 200, "steps_done": 200,
                               "complete": True, "max_task_error": 1e-3}
    return RunFacts(**{**base, **kw})  # type: ignore[arg-type]


# ----------------------------------------------------------------------------------
# verdict texts: what a reader of the summary gets, written out in full
# ----------------------------------------------------------------------------------
@pytest.mark.parametrize(("held", "shown"), [
    (19, "10"),     # 9.5 % exactly (19/200): two digits, rounded half to even -> 10
    (20, "10"),     # 10 %: an integer, not 10.0
    (18, "9.0"),    # below 9.5 %: one decimal
    (1, "0.5"),
    (101, "50"),    # 50.5 % -> 50 (half to even)
])
def test_held_share_is_shown_with_two_significant_digits(held: int, shown: str):
    """The behind_realtime reason: held share in %, as an integer from 9.5 % on (where
    rounding to an integer keeps two digits), else with one decimal; the limit as %."""
    f = facts(mode="realtime", held_steps=held, late_steps=2, watchdog_engagements=1,
              held_share_max=0.004)
    assert 100.0 * held / 200 > 0.4
    v = judge(f)
    assert v.outcome == "behind_realtime"
    assert v.reason == (f"could not keep real time: {shown} % of steps held (at most 0.4 %), "
                        "1 watchdog engagements, 2 late steps")


def test_off_path_reason_without_a_task_error():
    v = judge(facts(max_task_error=math.nan))
    assert (v.outcome, int(v.exit_code)) == ("off_path", 4)
    assert v.reason == ("max task error not known (not recorded or not finite); "
                        "the run cannot be said to follow the path")


def test_verdict_fields_carry_missing_messages():
    """The summary keys of the verdict, by name (the missing-message count among them)."""
    got = verdict_fields(facts(missing_messages=7))
    assert got["missing_messages"] == 7 and got["outcome"] == "incomplete"
    assert set(got) == {"outcome", "outcome_reason", "diverged", "mode", "steps_planned",
                        "steps_done", "late_steps", "held_steps", "held_share",
                        "watchdog_engagements", "foreign_messages", "missing_messages",
                        "task_error_tol"}


@pytest.mark.parametrize(("text", "message"), [
    ("not json", r"^run facts are not JSON: "),
    ("[1, 2]", r"^run facts are not a JSON object$"),
    ('"x"', r"^run facts are not a JSON object$"),
    ('{"mode": "headless"}', r"^run facts incomplete: "),
])
def test_from_json_errors_are_these_sentences(text: str, message: str):
    with pytest.raises(ValueError, match=message):
        RunFacts.from_json(text)


# ----------------------------------------------------------------------------------
# typed parameter access
# ----------------------------------------------------------------------------------
@pytest.mark.parametrize("value", [3.0, "1, 2", None, [1.0, "2"], [1.0, None], (1.0, 2.0)])
def test_param_floats_rejects_what_is_not_a_list_of_numbers(value: object):
    with pytest.raises(ConfigError) as err:
        rparams.param_floats({"q0": value}, "q0")
    assert err.value.name == "q0"
    assert str(err.value) == f"parameter 'q0' must be a list of numbers, got {value!r}"


def test_param_floats_gives_the_list_itself():
    value = [0.1, 2, -3.5]
    assert rparams.param_floats({"q0": value}, "q0") is value


@pytest.mark.parametrize("value", ["1.0", None, [1.0]])
def test_as_float_rejects_what_is_not_a_number(value: object):
    for get in (lambda: rparams.as_float("dt", value),
                lambda: rparams.param_float({"dt": value}, "dt")):
        with pytest.raises(ConfigError) as err:
            get()
        assert err.value.name == "dt"
        assert str(err.value) == f"parameter 'dt' must be a number, got {value!r}"
    assert rparams.param_float({"dt": 2}, "dt") == 2.0


# ----------------------------------------------------------------------------------
# an interrupted headless run
# ----------------------------------------------------------------------------------
@pytest.mark.parametrize("at_call", [1, 5])
def test_keyboard_interrupt_stops_the_run_interrupted(monkeypatch: pytest.MonkeyPatch,
                                                      at_call: int):
    """SIGINT (KeyboardInterrupt) in plant step number ``at_call``: the rows completed
    before it are kept (rows 0 .. at_call - 2 on the integer-ns dt grid), the facts say
    interrupted, not complete, and the verdict is ``interrupted`` (exit 130). Interrupted
    in the first step, no row is complete: empty int64 times and bool flags, no max task
    error (NaN)."""
    params = rparams.load_scenario(CONFIG / "linear.yaml", ["duration:=0.05"])
    step = sim.Plant.step
    calls = []

    def step_then_interrupt(self: sim.Plant, *args: object) -> bool:
        calls.append(1)
        if len(calls) == at_call:
            raise KeyboardInterrupt
        return step(self, *args)

    monkeypatch.setattr(sim.Plant, "step", step_then_interrupt)
    run = sim.run_headless(params)
    rows = at_call - 1
    dt_ns = round(float(params["dt"]) * 1e9)
    assert run.t_ns.dtype == np.int64 and run.saturated.dtype == np.bool_
    assert run.t_ns.tolist() == [i * dt_ns for i in range(rows)]
    assert run.q.shape == (rows, 3) and run.tau.shape == (rows, 3)
    assert run.facts.interrupted is True and run.facts.complete is False
    assert run.facts.steps_done == max(rows - 1, 0) and not run.facts.diverged
    if rows:        # max ||r_d - f(q)|| over the kept rows, f from the model
        robot = robot_from_params(params)
        err = [np.linalg.norm(rd - robot.ee_position(q)) for rd, q in zip(run.rd, run.q)]
        assert run.facts.max_task_error == pytest.approx(max(err), rel=1e-12, abs=1e-15)
    else:
        assert math.isnan(run.facts.max_task_error)
    v = judge(run.facts)
    assert (v.outcome, int(v.exit_code)) == ("interrupted", 130)


# ----------------------------------------------------------------------------------
# small helpers of the core with a contract of their own
# ----------------------------------------------------------------------------------
def test_plain_is_the_uncompiled_body():
    """``plain``: a compiled kernel's ``py_func``, and a plain function itself."""
    def body() -> None:
        return None

    compiled = SimpleNamespace(py_func=body)      # what numba.njit gives: .py_func
    assert _kernels.plain(compiled) is body
    assert _kernels.plain(body) is body


def test_exact_context_has_the_digits_asked_for_and_is_private():
    mpmath = pytest.importorskip("mpmath")
    before = mpmath.mp.dps
    ctx = exact.context(60)
    assert ctx.dps == 60 and mpmath.mp.dps == before and ctx is not mpmath.mp
    third = ctx.mpf(1) / 3
    # 1/3 to 60 digits: the error is below 10^-60, far below a double's 1e-17
    assert abs(third - ctx.mpf("0." + "3" * 70)) < ctx.mpf(10) ** -59
    assert abs(third - ctx.mpf(1.0 / 3.0)) > ctx.mpf(10) ** -18
    np.testing.assert_equal(float(third), 1.0 / 3.0)


# ----------------------------------------------------------------------------------
# coerce: the INTEGER type and a fixed array length, on schema entries made here (the
# shipped schema has neither, but coerce serves any ParamSpec)
# ----------------------------------------------------------------------------------
@pytest.fixture
def extra_specs(monkeypatch: pytest.MonkeyPatch) -> None:
    for spec in (rparams.ParamSpec("test.count", rparams.ParamType.INTEGER, 3, "a count [-]",
                                   (rparams.NODE_SIM,), range=(0.0, 10.0)),
                 rparams.ParamSpec("test.xyz", rparams.ParamType.DOUBLE_ARRAY, [0.0] * 3,
                                   "a point [m]", (rparams.NODE_SIM,), range=(-5.0, 5.0),
                                   length=3)):
        monkeypatch.setitem(rparams.SCHEMA, spec.name, spec)


@pytest.mark.usefixtures("extra_specs")
def test_integer_parameter_is_an_int_in_its_range():
    for good in (0, 7, 10):
        got = rparams.coerce("test.count", good)
        assert got == good and type(got) is int
    for bad in (True, False, 7.0, "7", None, [7]):
        with pytest.raises(ConfigError) as err:
            rparams.coerce("test.count", bad)
        assert err.value.name == "test.count"
        assert str(err.value) == f"parameter 'test.count' must be an integer, got {bad!r}"
    for out in (-1, 11):
        with pytest.raises(ConfigError) as err:
            rparams.coerce("test.count", out)
        assert err.value.name == "test.count"
        assert str(err.value) == f"parameter 'test.count' = {float(out)!r} is outside [0, 10]"


@pytest.mark.usefixtures("extra_specs")
def test_fixed_length_array_has_that_many_elements():
    assert rparams.coerce("test.xyz", [1, -2.5, 0]) == [1.0, -2.5, 0.0]
    for bad in ([1.0, 2.0], [1.0] * 4):
        with pytest.raises(ConfigError) as err:
            rparams.coerce("test.xyz", bad)
        assert err.value.name == "test.xyz"
        assert str(err.value) == f"parameter 'test.xyz' must have 3 elements, got {len(bad)}"


# ----------------------------------------------------------------------------------
# saturation after a tau_bound change, with limits below 1 N m
# ----------------------------------------------------------------------------------
def test_saturation_after_a_tau_bound_change_with_sub_newton_metre_limits():
    """A light arm (0.05 kg links, no gravity) with 0.7 N m limits, tau_bound changed at
    0.2 s: the change re-derives the quick check's threshold (||tau||^2 <= min(limit,
    tau_bound)^2 needs no clip); row by row as in a plant written here: tau_i is the law,
    the applied torque is tau_i clipped at the limits, ``saturated`` says whether the clip
    changed it, the next state is the integrator's step under the clipped torque. Rows
    with 0.7 < max|tau| <= ||tau|| <= 1 N m after the change must be clipped."""
    params = rparams.load_scenario(CONFIG / "linear.yaml", [
        "duration:=1.0", "gravity:=false", "robot.link_masses:=[0.05, 0.05, 0.05]",
        "robot.effort_limits:=[0.7, 0.7, 0.7]"])
    dt_ns = round(float(params["dt"]) * 1e9)
    change_row = 200
    run = sim.run_headless(params, [sim.Change(change_row * dt_ns, "tau_bound", 9.0e5)])
    assert not run.diverged
    robot = robot_from_params(params)
    ctrl = Controller(robot, LawConfig.from_params(params))
    traj = trajectory_from_params(params, robot)
    step = get_integrator(str(params["integrator"]))
    lim = np.full(3, 0.7)
    n = len(run.t_ns) - 1
    assert run.t_ns.tolist() == [i * dt_ns for i in range(n + 1)]
    checked = 0
    for i in range(n + 1):
        tau = ctrl.step(run.q[i], run.v[i], traj.sample(i * dt_ns * 1e-9)).tau
        np.testing.assert_allclose(run.tau[i], tau, rtol=1e-12, atol=1e-14)
        clipped = np.clip(tau, -lim, lim)
        assert bool(run.saturated[i]) == bool((np.abs(tau) > lim).any()), i
        if i > change_row and np.abs(tau).max() > 0.7 and tau @ tau <= 1.0:
            checked += 1
        if i < n:
            np.testing.assert_array_equal(run.applied[i + 1], clipped)
            q, v = step(robot, run.q[i], run.v[i], clipped, float(params["dt"]))
            np.testing.assert_allclose(run.q[i + 1], q, rtol=0, atol=1e-13)
            np.testing.assert_allclose(run.v[i + 1], v, rtol=0, atol=1e-11)
    assert checked > 10


@pytest.mark.parametrize("name", ["k", "regularization"])
def test_law_config_names_a_number_parameter_that_is_not_a_number(name: str):
    """LawConfig.from_params on a flat dict that was not coerced: the bad number is named."""
    with pytest.raises(ConfigError) as err:
        LawConfig.from_params({name: "2"})
    assert err.value.name == name
    assert str(err.value) == f"parameter '{name}' must be a number, got '2'"


def test_law_config_gains_become_float_arrays():
    """A gain given as a list of ints becomes a float array of those values; None means the
    schema's default (kp 400, kd 40, kd_null 40, written out here)."""
    cfg = LawConfig(kp=[100, 50], kd=[20, 10], kd_null=[1, 2, 3])  # type: ignore[arg-type]
    for got, want in ((cfg.kp, [100.0, 50.0]), (cfg.kd, [20.0, 10.0]),
                      (cfg.kd_null, [1.0, 2.0, 3.0])):
        assert got.dtype == np.float64 and got.tolist() == want
    none = LawConfig(kp=None, kd=None, kd_null=None)  # type: ignore[arg-type]
    for got, want in ((none.kp, [400.0] * 2), (none.kd, [40.0] * 2),
                      (none.kd_null, [40.0] * 3)):
        assert got.dtype == np.float64 and got.tolist() == want
