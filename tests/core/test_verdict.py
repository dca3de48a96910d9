"""redres_core.verdict: the one verdict of a run, on hand-made facts and on headless runs.

- every outcome from facts written here, with its exit code as a literal (0, 1, 3, 4, 130);
  the order of precedence and the boundaries of the two tolerances;
- the facts survive their JSON form (the plant's /diagnostics value) exactly, NaN as null;
  bad JSON is one clear ValueError;
- a headless run records its own facts: a diverging run stops at the first row whose
  torque leaves tau_bound (found here from the torques), an ordinary run's max task error
  is max ||r_d - f(q)|| of its rows, computed here.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from redres_core.params import load_scenario
from redres_core.sim import run_headless
from redres_core.verdict import FACTS_KEY, OUTCOMES, RunFacts, judge, tolerances, verdict_fields

LINEAR = Path(__file__).resolve().parents[2] / "config" / "linear.yaml"


def _facts(**kw: object) -> RunFacts:
    base: dict[str, object] = {"mode": "lockstep", "steps_planned": 5000, "steps_done": 5000,
                               "complete": True, "max_task_error": 1e-5}
    base.update(kw)
    return RunFacts(**base)  # type: ignore[arg-type]


@pytest.mark.parametrize(("facts", "outcome", "code", "needle"), [
    (_facts(), "ok", 0, ""),
    (_facts(mode="headless"), "ok", 0, ""),
    (_facts(diverged=True, diverged_reason="|tau| = 2e6 N m > tau_bound 1e6",
            steps_done=812), "diverged", 3, "tau_bound"),
    (_facts(complete=False, interrupted=True, steps_done=2224), "interrupted", 130,
     "2224 of 5000"),
    (_facts(complete=False, steps_done=1740), "incomplete", 1, "1740 of 5000"),
    (_facts(missing_messages=2), "incomplete", 1, "lacks 2 of the run's step messages"),
    (_facts(foreign_messages=3), "foreign_data", 4, "3 messages"),
    (_facts(mode="realtime", held_steps=1933, watchdog_engagements=7, late_steps=12),
     "behind_realtime", 4, "could not keep real time: 39 % of steps held"),
    (_facts(max_task_error=5.26), "off_path", 4, "5.26 m"),
    (_facts(max_task_error=math.nan), "off_path", 4, "not known"),
    (_facts(max_task_error=math.inf), "off_path", 4, "not known"),
])
def test_every_outcome_and_its_exit_code(facts: RunFacts, outcome: str, code: int,
                                         needle: str) -> None:
    v = judge(facts)
    assert v.outcome == outcome and int(v.exit_code) == code
    assert v.ok is (outcome == "ok")
    assert needle in v.reason
    assert (v.reason == "") is (outcome == "ok")
    assert v.headline == ("ok" if v.ok else f"{outcome.upper()} ({v.reason})")


def test_every_outcome_is_reachable() -> None:
    """The parametrized cases above cover the whole table."""
    seen = {judge(f).outcome for f in (
        _facts(), _facts(diverged=True), _facts(complete=False, interrupted=True),
        _facts(complete=False), _facts(foreign_messages=1), _facts(missing_messages=1),
        _facts(mode="realtime", held_steps=100), _facts(max_task_error=1.0))}
    assert seen == set(OUTCOMES)


def test_precedence_first_match_wins() -> None:
    # a diverged run that was also "interrupted" and off the path is diverged
    assert judge(_facts(diverged=True, interrupted=True, complete=False,
                        max_task_error=9.0)).outcome == "diverged"
    # interrupted before incomplete, foreign data, real time, path
    assert judge(_facts(complete=False, interrupted=True, foreign_messages=5,
                        mode="realtime", held_steps=4000,
                        max_task_error=3.0)).outcome == "interrupted"
    # a short run without a final report is incomplete, never diverged
    assert judge(_facts(complete=False, steps_done=10, max_task_error=7.0)).outcome == \
        "incomplete"
    assert judge(_facts(foreign_messages=1, mode="realtime", held_steps=4000)).outcome == \
        "foreign_data"
    assert judge(_facts(mode="realtime", held_steps=4000, max_task_error=5.0)).outcome == \
        "behind_realtime"


def test_missing_messages_precedence() -> None:
    # a record that lacks messages is incomplete before foreign data, real time and path
    assert judge(_facts(missing_messages=1, foreign_messages=3, mode="realtime",
                        held_steps=4000, max_task_error=9.0)).outcome == "incomplete"
    # but a diverged or interrupted run says so first
    assert judge(_facts(missing_messages=1, diverged=True)).outcome == "diverged"
    assert judge(_facts(missing_messages=1, interrupted=True)).outcome == "interrupted"


def test_expected_step_counts() -> None:
    """S steps done: the state at t_0 ... t_S, so S + 1 messages on each step topic; in
    realtime only the plant's own topics are known; nothing for an unfinished run."""
    from redres_core import topics as T
    from redres_core.verdict import expected_step_counts

    steps = ("/clock", "/joint_states", "/redres/reference", "/redres/torque",
             "/redres/controller_state")
    assert T.STEP_TOPICS == steps
    assert expected_step_counts(_facts(steps_done=3000)) == {t: 3001 for t in steps}
    assert expected_step_counts(_facts(mode="headless", steps_done=7)) == \
        {t: 8 for t in steps}
    assert expected_step_counts(_facts(mode="realtime", steps_done=10)) == \
        {"/clock": 11, "/joint_states": 11}
    for kw in ({"complete": False}, {"diverged": True}, {"interrupted": True}):
        assert expected_step_counts(_facts(**kw)) == {}


def test_tolerance_boundaries() -> None:
    # at the tolerance is still on the path; just above is not
    assert judge(_facts(max_task_error=0.01, task_error_tol=0.01)).ok
    assert judge(_facts(max_task_error=0.0100001, task_error_tol=0.01)).outcome == "off_path"
    assert judge(_facts(max_task_error=0.5, task_error_tol=1.0)).ok
    # held share: 50 of 5000 = 1 % is the limit (held_share_max 0.01); 51 is over
    assert judge(_facts(mode="realtime", held_steps=50)).ok
    assert judge(_facts(mode="realtime", held_steps=51)).outcome == "behind_realtime"
    # the share reads as it is: 106 of 3000 held is 3.5 %, not rounded to 4 or 0
    assert "3.5 % of steps held" in judge(_facts(mode="realtime", steps_done=3000,
                                                 held_steps=106)).reason
    # held steps count only in realtime mode (the watchdog is a realtime thing)
    assert judge(_facts(mode="lockstep", held_steps=4000)).ok
    assert judge(_facts(mode="realtime", held_steps=0, steps_done=0)).ok


def test_verdict_fields_of_every_summary() -> None:
    f = _facts(mode="realtime", held_steps=1933, watchdog_engagements=7, late_steps=12)
    d = verdict_fields(f)
    assert d["outcome"] == "behind_realtime" and d["diverged"] is False
    assert d["outcome_reason"].startswith("could not keep real time: 39 % of steps held")
    assert (d["mode"], d["late_steps"], d["held_steps"], d["watchdog_engagements"]) == \
        ("realtime", 12, 1933, 7)
    assert d["held_share"] == pytest.approx(1933 / 5000)
    assert d["steps_planned"] == 5000 and d["steps_done"] == 5000
    assert verdict_fields(_facts(diverged=True))["diverged"] is True
    json.dumps(d)                                   # plain JSON values only


def test_facts_json_round_trip() -> None:
    f = RunFacts(mode="realtime", steps_planned=5000, steps_done=2224, complete=False,
                 diverged=False, diverged_reason="", interrupted=True, late_steps=17,
                 held_steps=33, watchdog_engagements=2, foreign_messages=4,
                 max_task_error=0.1 + 0.2, task_error_tol=0.02, held_share_max=0.05)
    text = f.to_json()
    assert json.loads(text)["max_task_error"] == 0.1 + 0.2        # exact float
    assert RunFacts.from_json(text) == f
    # not known yet (the plant does not know the task error): null, back to NaN
    g = RunFacts(mode="lockstep", steps_planned=10, steps_done=3, complete=False)
    assert json.loads(g.to_json())["max_task_error"] is None
    back = RunFacts.from_json(g.to_json())
    assert math.isnan(back.max_task_error) and back.with_(max_task_error=0.0) == \
        g.with_(max_task_error=0.0)
    # a newer writer's extra key is ignored
    d = json.loads(f.to_json())
    d["something_new"] = 1
    assert RunFacts.from_json(json.dumps(d)) == f


@pytest.mark.parametrize(("text", "needle"), [
    ("{not json", "not JSON"),
    ("[1, 2]", "not a JSON object"),
    ('{"mode": "lockstep", "steps_planned": 3}', "incomplete"),
])
def test_bad_facts_json_is_one_clear_error(text: str, needle: str) -> None:
    with pytest.raises(ValueError, match=needle):
        RunFacts.from_json(text)


def test_facts_key_is_the_contract() -> None:
    assert FACTS_KEY == "run_facts"
    assert tolerances({}) == {"task_error_tol": 0.01, "held_share_max": 0.01}
    assert tolerances({"task_error_tol": 0.5, "held_share_max": 0.2}) == \
        {"task_error_tol": 0.5, "held_share_max": 0.2}


def test_headless_facts_of_a_diverging_run() -> None:
    """tau_bound below the run's peak: the run stops at the first row above it."""
    params = load_scenario(LINEAR, ["duration:=1.0", "tau_bound:=60"])
    full = run_headless(load_scenario(LINEAR, ["duration:=1.0"]))
    peak = np.abs(full.tau).max(axis=1)
    assert peak.max() > 60, "the scenario must exceed the bound for this test"
    first_over = int(np.flatnonzero(peak > 60)[0])
    run = run_headless(params)
    f = run.facts
    assert f.mode == "headless" and f.diverged and f.complete and not f.interrupted
    assert f.steps_planned == round(1.0 / 0.001) == 1000
    assert len(run.t_ns) == first_over + 1 and f.steps_done == first_over
    assert "tau_bound 60" in f.diverged_reason
    assert f"t = {first_over * 1e-3:.4f} s" in f.diverged_reason
    v = judge(f)
    assert v.outcome == "diverged" and int(v.exit_code) == 3
    s = run.summary()
    assert s["outcome"] == "diverged" and s["diverged"] is True
    assert s["outcome_reason"] == s["diverged_reason"] == f.diverged_reason


def test_headless_facts_of_a_non_finite_torque() -> None:
    run = run_headless(load_scenario(LINEAR, ["k:=20", "pinv:=literal", "gravity:=false",
                                              "damping:=false"]))
    f = run.facts
    assert f.diverged and "non-finite" in f.diverged_reason
    assert not np.isfinite(run.tau[-1]).all() and np.isfinite(run.tau[:-1]).all()
    assert f.steps_done == len(run.t_ns) - 1 < f.steps_planned == 5000
    assert int(judge(f).exit_code) == 3


def test_headless_facts_of_an_ordinary_run() -> None:
    run = run_headless(load_scenario(LINEAR, ["duration:=0.5", "task_error_tol:=0.02"]))
    f = run.facts
    want = float(np.linalg.norm(run.rd - run.r, axis=1).max())
    assert f.max_task_error == pytest.approx(want, rel=1e-12, abs=1e-15)
    assert (f.steps_planned, f.steps_done, f.complete, f.diverged) == (500, 500, True, False)
    assert (f.late_steps, f.held_steps, f.watchdog_engagements) == (0, 0, 0)
    assert f.task_error_tol == 0.02 and f.held_share_max == 0.01
    assert judge(f).ok
    # the same run with a tolerance below its error is off the path
    tight = run_headless(load_scenario(LINEAR, ["duration:=0.5",
                                                f"task_error_tol:={want / 2!r}"]))
    assert judge(tight.facts).outcome == "off_path"
    np.testing.assert_array_equal(tight.tau, run.tau)    # the verdict changes nothing else
