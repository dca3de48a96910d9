"""`redres analyze`, `compare`, `animate` and redres_analysis.analysis, without a ROS graph.

Bags come from `redres_core.sim.run_headless` + `redres_bag.headless.write_sim_bag` (or a
hand-made `bagio.BagWriter` bag for launch-like and broken cases), short scenarios.

- whole-run metrics of a headless bag equal `redres sim --json` (1e-12), and equal the
  in-process run's;
- a runtime k change splits the run exactly at the first row with the new k; segment
  metrics equal `summarize` on the simulator's arrays sliced there, computed here;
- the self-motion speed equals redres_core.metrics.null_space_speed row by row;
- a bag without controller_state: f(q), task error and cond recomputed from the model;
- a launch-like bag (declaration-only parameter events, diagnostics, a repeated message)
  gives the same metrics;
- broken inputs (truncated, foreign, no redres.params, not MCAP, missing path): exit != 0,
  one stderr line naming the bag, no traceback;
- compare of two scenarios of different lengths: one table row per bag;
- animate: a GIF with one frame per 1/fps of recorded time.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import redres_bag as bagio
from redres_analysis.analysis import analyze, metrics, segments, series_from_bag, series_from_run
from redres_analysis.bagmetrics import summarize_bag
from redres_bag.headless import custom_data, write_sim_bag
from redres_cli import cli
from redres_core import topics as T
from redres_core.metrics import METRIC_KEYS, null_space_speed, summarize
from redres_core.model import robot_from_params
from redres_core.params import load_scenario
from redres_core.sim import Change, run_headless

REPO = Path(__file__).resolve().parents[2]
LINEAR = REPO / "config" / "linear.yaml"
CIRCULAR = REPO / "config" / "circular.yaml"
REDRES = [str(Path(sys.executable).parent / "redres")]
SIM_JSON_KEYS = ("max_abs_tau", "rms_tau", "max_task_error", "final_task_error",
                 "max_abs_qdot", "max_cond", "effort", "steps", "t_end", "diverged")


def _close(a: float, b: float, tol: float = 1e-12) -> bool:
    return abs(a - b) <= tol * max(1.0, abs(a), abs(b))


def _main(argv: list[str]) -> tuple[int, str]:
    """Run the redres CLI in-process; return (exit code, stdout)."""
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = cli.main(argv)
    return rc, buf.getvalue()


def _run_cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*REDRES, *args], capture_output=True, text=True, timeout=120)


# --------------------------------------------------------------------------------------
# fixtures: small bags
# --------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def work(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("analyze")


@pytest.fixture(scope="module")
def gravity_bag(work: Path) -> tuple[Path, dict]:
    """linear, k = 2, gravity on, 1 s: the bag and `redres sim --json`."""
    bag = work / "linear_k2"
    rc, out = _main(["sim", str(LINEAR), "-p", "duration:=1.0", "--out", str(bag), "--json"])
    assert rc == 0
    return bag, json.loads(out)


@pytest.fixture(scope="module")
def change_run(work: Path) -> tuple[Path, object]:
    """linear, k = 0 -> 1 at t = 0.4 s, no gravity, 0.8 s: the bag and the SimRun."""
    params = load_scenario(LINEAR, ["duration:=0.8", "k:=0", "gravity:=false"])
    run = run_headless(params, [Change(400_000_000, "k", 1.0)])
    bag = write_sim_bag(run, work / "linear_k0_to_1", scenario="linear")
    return bag, run


@pytest.fixture(scope="module")
def circular_bag(work: Path) -> Path:
    bag = work / "circular_k1"
    rc, _ = _main(["sim", str(CIRCULAR), "-p", "duration:=0.5", "-p", "k:=1", "--out",
                   str(bag)])
    assert rc == 0
    return bag


# --------------------------------------------------------------------------------------
# metrics
# --------------------------------------------------------------------------------------


def test_analyze_reproduces_sim_json_metrics(gravity_bag: tuple[Path, dict],
                                             tmp_path: Path) -> None:
    bag, sim = gravity_bag
    out = tmp_path / "an"
    rc, stdout = _main(["analyze", str(bag), "--out", str(out)])
    assert rc == 0
    result = json.loads((out / "metrics.json").read_text())
    run = result["run"]
    assert run["steps"] == sim["steps"] == 1000
    assert run["diverged"] is sim["diverged"] is False
    for key in SIM_JSON_KEYS:
        if isinstance(sim[key], float):
            assert _close(run[key], sim[key]), (key, run[key], sim[key])
        else:
            assert run[key] == sim[key], key
    # redres launch's summary of the bag (summarize_bag) against the in-process simulator too
    ref = summarize_bag(bagio.read_bag(bag))
    for key in SIM_JSON_KEYS:
        if isinstance(sim[key], float):
            assert _close(ref[key], sim[key]), (key, ref[key], sim[key])
        else:
            assert ref[key] == sim[key], key
    assert ref["outcome"] == "ok" and ref["diverged_reason"] == ""
    assert set(METRIC_KEYS) <= set(ref)
    # one segment (no change), equal to the run, and a table row each
    assert len(result["segments"]) == 1
    assert result["segments"][0]["rows"] == [0, 1001]
    assert "| run " in stdout
    for name in ("tau.png", "joints.png", "task_error.png", "path.png", "cond.png"):
        assert (out / name).stat().st_size > 10_000, name


def test_default_output_is_inside_the_bag(gravity_bag: tuple[Path, dict],
                                          work: Path) -> None:
    src, _ = gravity_bag
    bag = work / "copy_for_default_out"
    shutil.copytree(src, bag)
    rc, _ = _main(["analyze", str(bag), "--no-plots"])
    assert rc == 0
    assert (bag / "analysis" / "metrics.json").is_file()
    assert bagio.is_complete(bag)               # the bag itself is still intact
    assert bagio.read_bag(bag).counts[T.TORQUE] == 1001


def test_series_from_run_equals_series_from_bag(change_run: tuple[Path, object]) -> None:
    bag, run = change_run
    a = series_from_bag(bagio.read_bag(bag))
    b = series_from_run(run)
    np.testing.assert_array_equal(a.t, b.t)
    np.testing.assert_array_equal(a.tau, b.tau)
    np.testing.assert_array_equal(a.q, b.q)
    np.testing.assert_array_equal(a.k, b.k)
    np.testing.assert_array_equal(a.rd, b.rd)
    assert metrics(a) == metrics(b)
    assert a.changes == b.changes == [(0.4, "/redres_controller", "k", 1.0)]


def test_segments_split_exactly_at_the_change(change_run: tuple[Path, object],
                                              tmp_path: Path) -> None:
    bag, run = change_run
    s = series_from_bag(bagio.read_bag(bag))
    segs = segments(s)
    assert len(segs) == 2
    first_new = int(np.flatnonzero(run.k == 1.0)[0])        # the simulator's own k column
    assert run.t_ns[first_new] == 400_000_000 and run.k[first_new - 1] == 0.0
    assert (segs[0].a, segs[0].b) == (0, first_new)
    assert (segs[1].a, segs[1].b) == (first_new, len(run.t_ns))
    assert segs[0].params == {"k": 0.0} and segs[0].changed == {}
    assert segs[1].params == {"k": 1.0} and segs[1].changed == {"k": 1.0}
    assert segs[1].t_start == pytest.approx(0.4, abs=1e-12)
    for seg, (a, b) in zip(segs, [(0, first_new), (first_new, len(run.t_ns))], strict=True):
        want = summarize(run.t[a:b], run.tau[a:b], run.task_error[a:b], run.v[a:b],
                         run.cond[a:b], diverged=False)
        got = metrics(s, seg.rows)
        for key in METRIC_KEYS:
            assert got[key] == want[key], (seg.index, key)
    # the two segments differ (k = 0 vs 1 matters), and the CLI writes the same
    assert metrics(s, segs[0].rows)["max_cond"] != metrics(s, segs[1].rows)["max_cond"]
    out = tmp_path / "an"
    rc, stdout = _main(["analyze", str(bag), "--out", str(out), "--no-plots"])
    assert rc == 0
    result = json.loads((out / "metrics.json").read_text())
    assert [sg["rows"] for sg in result["segments"]] == [[0, first_new],
                                                         [first_new, len(run.t_ns)]]
    assert result["segments"][1]["changed"] == {"k": 1.0}
    assert result["changes"] == [{"t": 0.4, "node": "/redres_controller", "name": "k",
                                  "value": 1.0}]
    assert "segment 1" in stdout and "k = 1" in stdout


def test_null_space_speed_matches_core(change_run: tuple[Path, object]) -> None:
    bag, run = change_run
    s = series_from_bag(bagio.read_bag(bag))
    robot = robot_from_params(run.params)
    want = np.array([null_space_speed(robot.jacobian(run.q[i]), run.v[i])
                     for i in range(len(run.t_ns))])
    m = metrics(s)
    assert m["null_space_speed_max"] == pytest.approx(want.max(), rel=1e-12)
    assert m["null_space_speed_rms"] == pytest.approx(math.sqrt(np.mean(want**2)), rel=1e-12)
    assert want.max() > 1e-3        # damping on, k = 0: the arm does move in the null space
    a = analyze(s)
    first_new = segments(s)[1].a
    assert a["segments"][0]["metrics"]["null_space_speed_max"] == pytest.approx(
        want[:first_new].max(), rel=1e-12)
    assert a["segments"][1]["metrics"]["null_space_speed_max"] == pytest.approx(
        want[first_new:].max(), rel=1e-12)


def _write_bag(path: Path, run: object, custom: dict[str, str], *,
               controller_state: bool = True, launch_extras: bool = False) -> Path:
    """Write ``run`` like runbag does, optionally without controller_state or with the
    extra messages of a launch bag (declarations, diagnostics, a repeated torque)."""
    fields = list(T.CONTROLLER_STATE_FIELDS)
    zeros = [0.0] * len(fields)
    with bagio.BagWriter(path, custom_data=custom, flush_interval_s=None) as w:
        topics = [T.CLOCK, T.JOINT_STATES, T.REFERENCE, T.TORQUE, T.PARAMETER_EVENTS]
        if controller_state:
            topics.append(T.CONTROLLER_STATE)
        if launch_extras:
            topics.append(T.DIAGNOSTICS)
        for topic in topics:
            w.add_topic(topic, T.TOPIC_TYPES[topic])
        if launch_extras:       # rclpy declarations (no changed parameters) at start-up
            for node in ("/redres_traj", "/redres_controller", "/redres_sim"):
                w.write(T.PARAMETER_EVENTS, 0, bagio.parameter_event(0, node, {}))
        for i, t in enumerate(int(x) for x in run.t_ns):
            w.write(T.CLOCK, t, bagio.clock(t))
            w.write(T.JOINT_STATES, t, bagio.joint_state(t, run.joint_names, run.q[i],
                                                         run.v[i], run.applied[i]))
            w.write(T.REFERENCE, t, bagio.reference(t, run.rd[i], run.rd_dot[i],
                                                    run.rd_ddot[i], run.s[i], run.sdot[i]))
            w.write(T.TORQUE, t, bagio.joint_state(t, run.joint_names, run.q[i], run.v[i],
                                                   run.tau[i]))
            if launch_extras and i == 3:    # a late duplicate of a torque message
                w.write(T.TORQUE, t, bagio.joint_state(t, run.joint_names, run.q[i],
                                                       run.v[i], run.tau[i]))
            if controller_state:
                values = [run.k[i], run.cond[i], run.task_error[i], run.r[i][0], run.r[i][1],
                          run.rdd_cmd[i][0], run.rdd_cmd[i][1], 1.0, 0.0, 1.0, 0.0]
                w.write(T.CONTROLLER_STATE, t, bagio.joint_state(t, fields, values, zeros,
                                                                 zeros))
            if launch_extras and i % 100 == 0:
                w.write(T.DIAGNOSTICS, t, bagio.diagnostic_array(
                    t, [(0, "redres_controller", "ok", {"k": str(run.k[i])})]))
    return path


def test_bag_without_controller_state_is_recomputed(change_run: tuple[Path, object],
                                                    tmp_path: Path) -> None:
    _, run = change_run
    bag = _write_bag(tmp_path / "no_cs", run, custom_data(run.params, "linear", "launch"),
                     controller_state=False)
    s = series_from_bag(bagio.read_bag(bag))
    assert s.changes == []          # no events in this bag; k from the parameters only
    np.testing.assert_allclose(s.r, run.r, rtol=0, atol=1e-12)
    np.testing.assert_allclose(s.task_error, run.task_error, rtol=0, atol=1e-12)
    # k unknown per row -> the initial k (0) everywhere: cond equals the run's before
    # the change only
    before = slice(0, 400)
    np.testing.assert_allclose(s.cond[before], run.cond[before], rtol=1e-9)


def test_launch_like_bag_gives_the_same_metrics(change_run: tuple[Path, object],
                                                tmp_path: Path) -> None:
    bag_sim, run = change_run
    bag = _write_bag(tmp_path / "launch_like", run, custom_data(run.params, "linear",
                                                                "launch"),
                     launch_extras=True)
    s = series_from_bag(bagio.read_bag(bag))
    ref = series_from_bag(bagio.read_bag(bag_sim))
    assert s.source == "launch"
    assert len(s) == len(run.t_ns)              # the repeated torque is dropped
    assert any("repeated stamp" in w for w in s.warnings)
    assert metrics(s) == metrics(ref)
    # no /parameter_events change recorded, but the k column changes: inferred, same split
    assert [(c[0], c[2], c[3]) for c in s.changes] == [(0.4, "k", 1.0)]
    assert [(g.a, g.b) for g in segments(s)] == [(g.a, g.b) for g in segments(ref)]


# --------------------------------------------------------------------------------------
# broken inputs
# --------------------------------------------------------------------------------------


def _broken_bags(root: Path, good: Path) -> dict[str, Path]:
    bags: dict[str, Path] = {}
    # truncated: a copy whose MCAP file lost its second half
    cut = root / "truncated"
    shutil.copytree(good, cut)
    mcap = next(cut.glob("*.mcap"))
    data = mcap.read_bytes()
    mcap.write_bytes(data[: len(data) // 2])
    bags["truncated"] = cut
    # foreign: a valid rosbag2 with other topics and no redres custom data
    foreign = root / "foreign"
    with bagio.BagWriter(foreign, custom_data={}, flush_interval_s=None) as w:
        w.add_topic("/chatter", "std_msgs/msg/String")
        w.add_topic(T.CLOCK, T.TOPIC_TYPES[T.CLOCK])
        for i in range(5):
            w.write("/chatter", i * 1000, bagio.typestore().types["std_msgs/msg/String"](
                data=f"hello {i}"))
            w.write(T.CLOCK, i * 1000, bagio.clock(i * 1000))
    bags["foreign"] = foreign
    # the redres topics, but no redres.params
    nop = root / "no_params"
    with bagio.BagWriter(nop, custom_data={T.META_SCENARIO: "linear"},
                         flush_interval_s=None) as w:
        for topic in (T.JOINT_STATES, T.TORQUE):
            w.add_topic(topic, T.TOPIC_TYPES[topic])
        for i in range(5):
            for topic in (T.JOINT_STATES, T.TORQUE):
                w.write(topic, i * 1000, bagio.joint_state(i * 1000, ["j1", "j2", "j3"],
                                                           [0.0] * 3, [0.0] * 3, [0.0] * 3))
    bags["no_params"] = nop
    # not MCAP: a bag directory whose data file is something else
    notm = root / "not_mcap"
    shutil.copytree(good, notm)
    next(notm.glob("*.mcap")).write_bytes(b"this is not an MCAP file\n" * 100)
    bags["not_mcap"] = notm
    # a plain file given as the bag
    plain = root / "plain.txt"
    plain.write_text("hello\n")
    bags["plain_file"] = plain
    bags["missing"] = root / "does_not_exist"
    return bags


@pytest.fixture(scope="module")
def broken(work: Path, gravity_bag: tuple[Path, dict]) -> dict[str, Path]:
    root = work / "broken"
    root.mkdir()
    return _broken_bags(root, gravity_bag[0])


@pytest.mark.parametrize("case", ["truncated", "foreign", "no_params", "not_mcap",
                                  "plain_file", "missing"])
def test_analyze_broken_input_is_one_clear_line(case: str, broken: dict[str, Path],
                                                tmp_path: Path) -> None:
    bag = broken[case]
    r = _run_cli("analyze", str(bag), "--out", str(tmp_path / "out"))
    assert r.returncode != 0
    assert "Traceback" not in r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith("redres analyze: error: ")
    assert str(bag) in lines[0]
    expect = {"truncated": "incomplete", "foreign": "not a redres run",
              "no_params": "redres.params", "not_mcap": "not an MCAP file",
              "plain_file": "not a bag directory", "missing": "does not exist"}[case]
    assert expect in lines[0]
    assert not (tmp_path / "out" / "metrics.json").exists()


@pytest.mark.parametrize("command", ["compare", "animate"])
def test_compare_and_animate_report_broken_bags(command: str, broken: dict[str, Path],
                                                gravity_bag: tuple[Path, dict],
                                                tmp_path: Path) -> None:
    bag = broken["foreign"]
    args = ([command, str(gravity_bag[0]), str(bag), "--out", str(tmp_path / "c")]
            if command == "compare" else [command, str(bag), "--out", str(tmp_path / "a.gif")])
    r = _run_cli(*args)
    assert r.returncode == 2
    assert "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and str(bag) in r.stderr


# --------------------------------------------------------------------------------------
# compare and animate
# --------------------------------------------------------------------------------------


def test_compare_different_scenarios(gravity_bag: tuple[Path, dict], circular_bag: Path,
                                     change_run: tuple[Path, object], tmp_path: Path) -> None:
    bags = [gravity_bag[0], circular_bag, change_run[0]]
    out = tmp_path / "cmp"
    rc, stdout = _main(["compare", *map(str, bags), "--out", str(out)])
    assert rc == 0
    table = [ln for ln in stdout.splitlines() if ln.startswith("|")]
    assert len(table) == 2 + len(bags)           # header, separator, one row per bag
    for bag in bags:
        assert sum(bag.name in ln for ln in table) == 1
    with (out / "compare.csv").open(encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["label"] for r in rows] == [b.name for b in bags]
    assert [r["scenario"] for r in rows] == ["linear", "circular", "linear"]
    assert [r["path"] for r in rows] == ["linear", "circular", "linear"]
    assert [r["k"] for r in rows] == ["2", "1", "0 → 1"]
    assert [r["gravity"] for r in rows] == ["on", "on", "off"]
    runs = json.loads((out / "compare.json").read_text())["runs"]
    assert [r["steps"] for r in runs] == [1000, 500, 800]
    assert _close(runs[0]["max_abs_tau"], gravity_bag[1]["max_abs_tau"])
    for name in ("tau_overlay.png", "task_error_overlay.png"):
        assert (out / name).stat().st_size > 10_000


def test_animate_writes_a_gif(change_run: tuple[Path, object], tmp_path: Path) -> None:
    from PIL import Image

    bag, run = change_run
    out = tmp_path / "arm.gif"
    rc, stdout = _main(["animate", str(bag), "--out", str(out), "--fps", "20"])
    assert rc == 0
    with Image.open(out) as im:
        frames = im.n_frames
        assert im.info["duration"] == 50          # 20 fps: real-time playback
        im.seek(frames - 1)
        last = np.asarray(im.convert("RGB"))
        im.seek(0)
        first = np.asarray(im.convert("RGB"))
    # 0.8 s recorded at 20 fps: frames at 0, 0.05, ..., 0.8 s
    assert frames == round(0.8 * 20) + 1
    assert (first != last).any()                  # the arm moved
    rc, _ = _main(["animate", str(bag), "--out", str(tmp_path / "fast.gif"), "--fps", "20",
                   "--speed", "2"])
    assert rc == 0
    with Image.open(tmp_path / "fast.gif") as im:
        assert im.n_frames == round(0.8 * 20 / 2) + 1


@pytest.mark.skipif(shutil.which("ffmpeg") is not None, reason="ffmpeg is installed")
def test_animate_mp4_without_ffmpeg_is_a_clear_error(change_run: tuple[Path, object],
                                                     tmp_path: Path) -> None:
    r = _run_cli("animate", str(change_run[0]), "--out", str(tmp_path / "a.mp4"))
    assert r.returncode == 2
    assert "ffmpeg" in r.stderr and ".gif" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "a.mp4").exists()


def test_compare_refuses_one_bag_and_an_existing_out(gravity_bag: tuple[Path, dict],
                                                    circular_bag: Path,
                                                    tmp_path: Path) -> None:
    r = _run_cli("compare", str(gravity_bag[0]), "--out", str(tmp_path / "one"))
    assert r.returncode == 2 and "Traceback" not in r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "two or more bags" in lines[0], r.stderr
    assert not (tmp_path / "one").exists()
    out = tmp_path / "taken"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    r = _run_cli("compare", str(gravity_bag[0]), str(circular_bag), "--out", str(out))
    assert r.returncode == 2 and "Traceback" not in r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "already exists" in lines[0] and str(out) in lines[0]
    assert sorted(p.name for p in out.iterdir()) == ["keep.txt"]
    assert (out / "keep.txt").read_text() == "mine"
    assert "two or more" in _run_cli("compare", "--help").stdout


def test_missing_topic_is_not_also_listed_as_present(change_run: tuple[Path, object],
                                                     tmp_path: Path) -> None:
    """/joint_states registered but empty: named missing, not among the topics it has."""
    _, run = change_run
    bag = tmp_path / "no_js"
    with bagio.BagWriter(bag, custom_data=custom_data(run.params, "linear", "launch"),
                         flush_interval_s=None) as w:
        for topic in (T.CLOCK, T.JOINT_STATES, T.TORQUE):
            w.add_topic(topic, T.TOPIC_TYPES[topic])
        for i in range(5):
            t = int(run.t_ns[i])
            w.write(T.CLOCK, t, bagio.clock(t))
            w.write(T.TORQUE, t, bagio.joint_state(t, run.joint_names, run.q[i], run.v[i],
                                                   run.tau[i]))
    r = _run_cli("analyze", str(bag), "--out", str(tmp_path / "an"))
    assert r.returncode == 2
    (line,) = r.stderr.strip().splitlines()
    assert line.count(T.JOINT_STATES) == 1, line
    assert "missing or empty topics /joint_states" in line
    assert T.TORQUE in line and T.CLOCK in line       # what it does have


def test_figure_titles_and_table_carry_the_outcome(tmp_path: Path) -> None:
    """A diverging run: DIVERGED with its reason in the header and the figure titles."""
    from redres_analysis.plots import run_title

    bag = tmp_path / "div"
    rc, _ = _main(["sim", str(LINEAR), "-p", "tau_bound:=60", "-p", "duration:=1.0",
                   "--out", str(bag)])
    assert rc == 3
    s = series_from_bag(bagio.read_bag(bag))
    assert s.diverged and s.verdict.outcome == "diverged"
    assert "DIVERGED (|tau|" in run_title(s) and "tau_bound 60" in run_title(s)
    rc, stdout = _main(["analyze", str(bag), "--out", str(tmp_path / "an"), "--no-plots"])
    assert rc == 0 and "DIVERGED (|tau|" in stdout
    m = json.loads((tmp_path / "an" / "metrics.json").read_text())
    assert (m["outcome"], m["run"]["diverged"]) == ("diverged", True)
    assert m["diverged_reason"] == m["outcome_reason"]
