"""The by-hand recipe end to end: three nodes started as a ROS user would
(``--ros-args --params-file``), ``redres record``, the lifecycle transitions through the
nodes' standard services (``redres lifecycle set``), ``redres analyze`` on its bag; and
``/rosout`` in a launch's bag.

Real processes, each test on its own ROS_DOMAIN_ID, waits on events with deadlines.
"""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest
import rosutil
from rosutil import BIN, REPO, Procs, domain, ros_env, wait_until

import redres_bag as bagio
from redres_core import topics as T
from redres_core.params import load_scenario, yaml_load

SCENARIO = REPO / "config" / "linear.yaml"
# long enough that the recorder sees every node's parameter services while the run goes,
# also on a loaded machine (a node that ends first is named and the bag kept: exit 1)
OVERRIDE = "duration:=3.0"

pytestmark = pytest.mark.skipif(not rosutil.have_node_executables(),
                                reason="node executables not installed yet")


def _redres(*args: str, env: dict[str, str] | None = None
            ) -> subprocess.CompletedProcess[str]:
    return subprocess.run([str(BIN / "redres"), *args], capture_output=True, text=True,
                          timeout=300, env=env)


def _lifecycle(*args: str, env: dict[str, str]) -> str:
    """``redres lifecycle ARGS`` (generous timeout: a loaded machine); its stdout."""
    r = _redres("lifecycle", *args[:1], "--timeout", "60", *args[1:], env=env)
    assert r.returncode == 0, (args, r.stdout, r.stderr)
    return r.stdout.strip()


def _rosout(bag: Path) -> list[tuple[str, str]]:
    """(node name, message) of every /rosout message of ``bag`` (rosbags' own reader)."""
    from rosbags.highlevel import AnyReader

    out = []
    with AnyReader([bag]) as reader:
        conns = [c for c in reader.connections if c.topic == "/rosout"]
        assert conns, f"no /rosout connection in {bag}"
        assert conns[0].msgtype == "rcl_interfaces/msg/Log"
        for conn, _t, raw in reader.messages(connections=conns):
            msg = reader.deserialize(raw, conn.msgtype)
            out.append((msg.name, msg.msg))
    return out


def test_record_by_hand_then_analyze(tmp_path):
    """Record a graph started by hand and driven through its lifecycle; the bag carries the
    nodes' parameters, `redres analyze` accepts it, and its metrics and torques equal
    `redres sim` of the same scenario and override (the lockstep graph is bit-identical to
    headless)."""
    bag = tmp_path / "bag"
    with domain() as dom, Procs(tmp_path / "logs") as procs:
        env = ros_env(dom)
        rec = procs.start("record", [str(BIN / "redres"), "record", "--out", str(bag),
                                     "--timeout", "240"], env)
        wait_until(lambda: "recording into" in rec.stderr() or rec.poll() is not None, 60,
                   "redres record ready")
        assert rec.poll() is None, rec.logs()
        nodes = ("redres_traj", "redres_controller", "redres_sim")
        for name in nodes:
            procs.start(name, [str(BIN / name), "--ros-args", "--params-file",
                               str(SCENARIO), "-p", OVERRIDE], env)
        for name in nodes:
            assert _lifecycle("get", name, env=env) == "unconfigured [1]"
            _lifecycle("set", name, "configure", env=env)
        wait_until(lambda: "activate them" in rec.stderr() or rec.poll() is not None, 60,
                   "redres record: topics up")
        assert rec.poll() is None, rec.logs()
        for name in nodes:            # the plant last: its activation starts the run
            _lifecycle("set", name, "activate", env=env)
        rc = rec.wait(240)
        assert rc == 0, rec.logs()
    assert rec.stdout().strip().splitlines()[-1] == str(bag)
    assert bagio.is_complete(bag)

    data = bagio.read_bag(bag)
    assert data.custom_data[T.META_SOURCE] == "record"
    assert data.custom_data[T.META_SCENARIO] == "by_hand"
    # the parameters the nodes were started with, resolved as the launcher does
    stored = yaml_load(data.custom_data[T.META_PARAMS])
    want = load_scenario(SCENARIO, [OVERRIDE])
    flat: dict = {}
    for section in stored.values():
        flat.update(section["ros__parameters"])
    assert flat == want
    # /rosout of the hand-started nodes is in the bag (the plant says its run started)
    logs = _rosout(bag)
    assert any(name == "redres_sim" and "run started" in text for name, text in logs), logs

    an = _redres("analyze", str(bag), "--out", str(tmp_path / "an"))
    assert an.returncode == 0, an.stderr
    sim_bag = tmp_path / "simbag"
    sim = _redres("sim", str(SCENARIO), "-p", OVERRIDE, "--out", str(sim_bag))
    assert sim.returncode == 0, sim.stderr
    an_sim = _redres("analyze", str(sim_bag), "--out", str(tmp_path / "an_sim"))
    assert an_sim.returncode == 0, an_sim.stderr

    got = json.loads((tmp_path / "an" / "metrics.json").read_text())
    ref = json.loads((tmp_path / "an_sim" / "metrics.json").read_text())
    assert got["outcome"] == "ok" and got["steps_done"] == 3000, got
    for key in ("outcome", "steps_done", "steps_planned", "params", "run", "segments"):
        assert got[key] == ref[key], key
    sim_tau = bagio.read_bag(sim_bag).torque.effort
    assert data.torque.effort.shape == sim_tau.shape
    assert np.array_equal(data.torque.effort, sim_tau)


def test_rosout_in_a_launch_bag(tmp_path):
    """A launch records /rosout (the three nodes' log lines) and its count check passes."""
    bag = tmp_path / "bag"
    env = ros_env(0)
    env.pop("ROS_DOMAIN_ID")          # the launcher leases its own domain
    r = _redres("launch", str(SCENARIO), "-p", OVERRIDE, "--out", str(bag), "--json",
                env=env)
    assert r.returncode == 0, r.stderr
    names = {name for name, _ in _rosout(bag)}
    assert {"redres_sim", "redres_controller", "redres_traj"} <= names, names
    data = bagio.read_bag(bag)
    assert T.META_FOREIGN in data.custom_data and data.custom_data[T.META_FOREIGN] == "0"


def test_resolve_params_takes_each_from_its_nodes_and_refuses_disagreement():
    """The fetched per-node parameters become the scenario's flat dict (array values as
    rclpy gives them); nodes that disagree on a shared parameter are named."""
    import array

    from redres_core.params import NODE_CONTROLLER, NODE_SIM, NODE_TRAJ, SCHEMA
    from redres_recorder.byhand import RecordError, resolve_params

    want = load_scenario(SCENARIO, ["k:=1.5"])
    per_node = {n: {name: (array.array("d", v) if isinstance(v, list) and v
                           and isinstance(v[0], float) else v)
                    for name, v in want.items() if n in SCHEMA[name].nodes}
                for n in (NODE_TRAJ, NODE_CONTROLLER, NODE_SIM)}
    assert resolve_params(per_node) == want
    per_node[NODE_SIM]["dt"] = 0.002
    with pytest.raises(RecordError, match=r"disagree on parameter dt: .*/redres_sim 0.002"):
        resolve_params(per_node)


def test_final_facts_only_for_an_ended_run():
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

    from redres_core.verdict import FACTS_KEY, RunFacts
    from redres_recorder.byhand import final_facts

    def array_of(facts: RunFacts) -> DiagnosticArray:
        return DiagnosticArray(status=[DiagnosticStatus(
            name="redres_sim", values=[KeyValue(key=FACTS_KEY, value=facts.to_json())])])

    running = RunFacts(mode="lockstep", steps_planned=10, steps_done=3, complete=False)
    assert final_facts(array_of(running)) is None
    done = running.with_(steps_done=10, complete=True)
    assert final_facts(array_of(done)) == done
    assert final_facts(DiagnosticArray()) is None


def test_record_sigint_keeps_a_complete_bag_and_says_what_is_missing(tmp_path):
    """SIGINT before any node came: exit 130, the bag is complete and the line names the
    nodes whose parameters were not fetched."""
    import signal

    bag = tmp_path / "bag"
    with domain() as dom, Procs(tmp_path / "logs") as procs:
        rec = procs.start("record", [str(BIN / "redres"), "record", "--out", str(bag)],
                          ros_env(dom))
        wait_until(lambda: "recording into" in rec.stderr() or rec.poll() is not None, 60,
                   "redres record ready")
        assert procs.stop(rec, signal.SIGINT, grace=30) == 130, rec.logs()
    assert rec.stdout().strip().splitlines()[-1] == str(bag)
    assert "parameters of /redres_traj, /redres_controller, /redres_sim not fetched" \
        in rec.stderr(), rec.stderr()
    assert bagio.is_complete(bag)
    assert T.META_PARAMS not in bagio.read_bag(bag).custom_data
