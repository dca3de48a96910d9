"""`redres sim`: the headless command line, its JSON, its bag, and its errors."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import redres_bag as bagio
from redres_core import _kernels, sim
from redres_core import params as P

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / "config"
REDRES = [sys.executable, "-m", "redres_cli.cli"]
KEYS = ("max_abs_tau", "rms_tau", "max_task_error", "final_task_error", "max_abs_qdot",
        "max_cond", "diverged", "t_end", "steps", "wall_s", "rtf",
        # the verdict (redres_core.verdict.verdict_fields)
        "outcome", "outcome_reason", "mode", "late_steps", "held_steps",
        "watchdog_engagements", "steps_planned")


def redres(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*REDRES, *args], cwd=cwd, capture_output=True, text=True,
                          timeout=120, env={**os.environ, "PYTHONWARNINGS": "ignore"})


def test_json_is_one_object_with_the_keys_and_matches_the_core(tmp_path: Path) -> None:
    out = tmp_path / "bag"
    res = redres("sim", str(CONFIG / "linear.yaml"), "-p", "duration:=0.4", "-p", "k:=1",
                 "-p", "gravity:=false", "--json", "--out", str(out), cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    summary = json.loads(res.stdout)          # exactly one JSON document on stdout
    assert set(KEYS) <= set(summary)
    assert summary["steps"] == 400 and summary["t_end"] == pytest.approx(0.4)
    assert summary["diverged"] is False
    assert (summary["outcome"], summary["outcome_reason"], summary["mode"]) == \
        ("ok", "", "headless")
    assert (summary["late_steps"], summary["held_steps"], summary["watchdog_engagements"]) \
        == (0, 0, 0)
    run = sim.run_headless(P.load_scenario(CONFIG / "linear.yaml",
                                           ["duration:=0.4", "k:=1", "gravity:=false"]))
    expect = run.summary()
    for key in ("max_abs_tau", "rms_tau", "max_task_error", "max_cond", "max_abs_qdot"):
        assert summary[key] == expect[key]    # deterministic: bit-identical
    data = bagio.read_bag(out)
    assert data.counts["/redres/torque"] == 401 and data.counts["/joint_states"] == 401
    np.testing.assert_array_equal(data.torque.effort, run.tau)
    np.testing.assert_array_equal(data.joint_states.position, run.q)
    # the bag carries the resolved scenario, re-runnable as is
    params_file = tmp_path / "again.yaml"
    params_file.write_text(data.custom_data["redres.params"])
    assert P.load_scenario(params_file) == run.params


def test_set_at_changes_k_from_the_first_step_at_or_after_the_time(tmp_path: Path) -> None:
    out = tmp_path / "bag"
    res = redres("sim", str(CONFIG / "hold.yaml"), "-p", "duration:=0.3", "--set-at",
                 "0.1005@k:=1", "--out", str(out), cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    data = bagio.read_bag(out)
    k = data.controller_state.column("k")
    first = int(np.argmax(k == 1.0))
    assert data.controller_state.t_ns[first] == 101_000_000     # ceil to the 1 ms grid
    assert (k[:first] == 2.0).all() and (k[first:] == 1.0).all()
    assert [(t, name, values) for t, name, values in data.parameter_events] == [
        (101_000_000, "/redres_controller", {"k": 1.0})]


def test_set_at_a_gain_array_is_applied_and_recorded(tmp_path: Path) -> None:
    """``--set-at 0.1@kp:=[100,100]``: the bag records the array change as a
    ``/parameter_events`` double array (as a running graph's would be), and the torques up
    to it equal the run without the change while those after it do not."""
    out, ref = tmp_path / "bag", tmp_path / "ref"
    args = ("sim", str(CONFIG / "linear.yaml"), "-p", "duration:=0.2", "-p", "settle:=0.0")
    res = redres(*args, "--set-at", "0.1@kp:=[100,100]", "--out", str(out), cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert redres(*args, "--out", str(ref), cwd=tmp_path).returncode == 0
    data, base = bagio.read_bag(out), bagio.read_bag(ref)
    assert data.parameter_events == [(100_000_000, "/redres_controller",
                                      {"kp": [100.0, 100.0]})]
    t = data.torque.t_ns
    before = t < 100_000_000
    np.testing.assert_array_equal(data.torque.effort[before], base.torque.effort[before])
    assert not np.array_equal(data.torque.effort[~before], base.torque.effort[~before])


@pytest.mark.parametrize(("args", "needle"), [
    (["missing.yaml"], "missing.yaml"),
    (["BAD_YAML"], "not valid YAML"),
    (["LINEAR", "-p", "kk:=1"], "unknown parameter 'kk'"),
    (["LINEAR", "-p", "k:=.nan"], "'k' must be finite"),
    (["LINEAR", "-p", "k:=inf"], "'k' must be finite"),
    (["LINEAR", "-p", "dt:=0"], "'dt'"),
    (["LINEAR", "-p", "dt:=-0.001"], "'dt'"),
    (["LINEAR", "-p", "duration:=0"], "'duration'"),
    (["LINEAR", "-p", "gravity:=maybe"], "'gravity' must be a bool"),
    (["LINEAR", "-p", "k"], "name:=value"),
    (["NOT_PARAMS"], "not a ROS params file"),
])
def test_bad_input_is_one_line_naming_it_and_nothing_under_bags(
        tmp_path: Path, args: list[str], needle: str) -> None:
    (tmp_path / "bad.yaml").write_text("/**:\n  ros__parameters:\n    k: [1, 2\n")
    (tmp_path / "list.yaml").write_text("- 1\n- 2\n")
    subst = {"LINEAR": str(CONFIG / "linear.yaml"), "BAD_YAML": str(tmp_path / "bad.yaml"),
             "NOT_PARAMS": str(tmp_path / "list.yaml")}
    res = redres("sim", *[subst.get(a, a) for a in args], cwd=tmp_path)
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], res.stderr
    assert "Traceback" not in res.stderr and res.stdout == ""
    assert not (tmp_path / "bags").exists() or not any((tmp_path / "bags").iterdir())


def test_existing_bag_is_refused_before_running(tmp_path: Path) -> None:
    out = tmp_path / "bag"
    out.mkdir()
    (out / "keep.txt").write_text("recorded")
    res = redres("sim", str(CONFIG / "hold.yaml"), "--out", str(out), cwd=tmp_path)
    assert res.returncode == 2 and "already exists" in res.stderr
    assert (out / "keep.txt").read_text() == "recorded"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bag"]


def test_divergence_stops_the_run_and_is_reported(tmp_path: Path) -> None:
    res = redres("sim", str(CONFIG / "linear.yaml"), "-p", "k:=20", "-p", "pinv:=literal",
                 "-p", "gravity:=false", "-p", "damping:=false", "--json", "--no-bag",
                 cwd=tmp_path)
    assert res.returncode == 3, res.stderr            # ExitCode.DIVERGED
    summary = json.loads(res.stdout)
    assert summary["diverged"] is True and summary["t_end"] < 1.0
    assert summary["diverged_reason"]
    assert summary["outcome"] == "diverged"
    assert summary["outcome_reason"] == summary["diverged_reason"]
    assert summary["mode"] == "headless" and summary["steps_planned"] == 5000
    assert summary["steps_done"] == summary["steps"] < 5000
    assert "diverged" in res.stderr and len(res.stderr.strip().splitlines()) == 1


def test_compiled_and_plain_kernels_agree() -> None:
    """The numba kernel and the same code run by numpy agree to rounding."""
    if not _kernels.JIT:
        pytest.skip("numba is off (REDRES_JIT=0)")
    prm = P.load_scenario(CONFIG / "circular.yaml")
    robot, traj, cfg = sim.build(prm)
    rng = np.random.default_rng(3)
    for k in (-3.0, 0.0, 2.0, 20.0):
        q, v = rng.uniform(-2, 2, 3), rng.uniform(-1, 1, 3)
        t = robot.terms(q, v)
        ref = traj.sample(1.3)
        args = (t.M, t.nle, t.r, t.J, t.dJv, v, ref.rd, ref.rd_dot, ref.rd_ddot, k, cfg.kp,
                cfg.kd, cfg.kd_null, True, 0.0)
        fast = _kernels.robust_torque(*args)
        plain = _kernels.robust_torque.py_func(*args)
        scale = float(np.abs(plain[0]).max())
        assert np.abs(fast[0] - plain[0]).max() <= 1e-11 * scale
        assert math.isclose(fast[1], plain[1], rel_tol=1e-8)


def test_the_bag_records_the_plant_facts(tmp_path: Path) -> None:
    """One final /diagnostics status of redres_sim carrying run_facts, as the plant's."""
    from redres_analysis.bagverdict import verdict_of_bag
    from redres_core.verdict import FACTS_KEY, RunFacts, judge

    out = tmp_path / "bag"
    res = redres("sim", str(CONFIG / "linear.yaml"), "-p", "duration:=0.3", "--out",
                 str(out), cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    data = bagio.read_bag(out)
    plant = [d for d in data.diagnostics if d.name == "redres_sim"]
    assert len(plant) == 1 and data.counts["/diagnostics"] == 1
    status = plant[0]
    assert status.t_ns == 300_000_000 and status.hardware_id == "redres"
    assert status.level == 0 and "run complete: 300 steps" in status.message
    run = sim.run_headless(P.load_scenario(CONFIG / "linear.yaml", ["duration:=0.3"]))
    assert status.values[FACTS_KEY] == run.facts.to_json()
    facts = RunFacts.from_json(status.values[FACTS_KEY])
    assert (facts.mode, facts.steps_planned, facts.steps_done, facts.complete) == \
        ("headless", 300, 300, True)
    # the one bag -> verdict path reads it back: the same facts, the same verdict
    got, verdict = verdict_of_bag(data)
    assert got == run.facts and verdict == judge(run.facts) and verdict.ok
    # the torques are those of the run, bit for bit (the status changes nothing else)
    np.testing.assert_array_equal(data.torque.effort, run.tau)


def test_text_summary_states_outcome_mode_and_realtime_counters(tmp_path: Path) -> None:
    res = redres("sim", str(CONFIG / "hold.yaml"), "-p", "duration:=0.2", "--no-bag",
                 cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    rows = {ln.split("  ")[1].strip(): ln for ln in res.stdout.splitlines()
            if ln.startswith("  ") and len(ln.split("  ")) > 2}
    assert "OK" in rows["outcome"] and "headless" in rows["mode"]
    assert rows["late / held steps"].rstrip().endswith("0 / 0")
    assert rows["watchdog engagements"].rstrip().endswith("0")


def test_off_the_path_exits_4_with_the_reason(tmp_path: Path) -> None:
    res = redres("sim", str(CONFIG / "linear.yaml"), "-p", "duration:=0.3", "-p",
                 "task_error_tol:=1e-12", "--json", "--out", str(tmp_path / "bag"),
                 cwd=tmp_path)
    assert res.returncode == 4, res.stderr                # ExitCode.UNTRUE
    summary = json.loads(res.stdout)
    # the error recorded per step in the bag, maximised here
    err = bagio.read_bag(tmp_path / "bag").controller_state.column("task_error")
    assert err.max() > 1e-12
    assert summary["outcome"] == "off_path" and summary["diverged"] is False
    assert f"{err.max():.3g} m > task_error_tol 1e-12 m" in summary["outcome_reason"]
    assert "off_path" in res.stderr and "Traceback" not in res.stderr
    assert bagio.is_complete(tmp_path / "bag")            # the run is still recorded
