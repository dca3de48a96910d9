"""`redres lifecycle get|set|list|nodes` against real running lifecycle nodes, on a
ROS_DOMAIN_ID of this module's own.

Targets: tiny rclpy.lifecycle nodes written here (one whose transitions succeed, one whose
configure fails) and a plain node, all in one child process that prints every transition
callback it runs (the independent record of what the node did); a fake lifecycle node
whose change_state never answers (it applies the transition or not).

Exit codes (redres_core.errors.ExitCode): bad input 2 (a label that is no transition, a
transition the node's state does not offer), a node that does not answer or a transition
that failed 1, naming the node. Every command must end: each is bounded by the subprocess
timeout (a generous bound, not a speed target); functional calls pass a generous --timeout
so that a loaded machine passes.
"""

from __future__ import annotations

import subprocess
import sys
import textwrap

import pytest
from rosutil import (
    Procs,
    domain,
    python_child,
    redres_many,
    ros_env,
    wait_until,
)

from redres_core.errors import ExitCode

STUB = textwrap.dedent("""
    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn
    from rclpy.node import Node

    class Stub(LifecycleNode):
        def __init__(self, name, configure_ok):
            super().__init__(name)
            self.configure_ok = configure_ok

        def say(self, what, state):
            print(f"{self.get_name()} {what} from {state.label}", flush=True)

        def on_configure(self, state):
            self.say("on_configure", state)
            return (TransitionCallbackReturn.SUCCESS if self.configure_ok
                    else TransitionCallbackReturn.FAILURE)

        def on_cleanup(self, state):
            self.say("on_cleanup", state)
            return TransitionCallbackReturn.SUCCESS

        def on_activate(self, state):
            self.say("on_activate", state)
            return super().on_activate(state)

        def on_deactivate(self, state):
            self.say("on_deactivate", state)
            return super().on_deactivate(state)

        def on_shutdown(self, state):
            self.say("on_shutdown", state)
            return TransitionCallbackReturn.SUCCESS

    rclpy.init()
    ex = SingleThreadedExecutor()
    for node in (Stub("redres_lc_stub", True), Stub("redres_lc_failing", False),
                 Node("redres_lc_plain")):
        ex.add_node(node)
    print("up", flush=True)
    try:
        ex.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
""")

#: the lifecycle services by hand; change_state applies configure ("apply") or not
#: ("drop") and never answers (as when rmw loses an answer)
LOSSY = textwrap.dedent("""
    import sys, threading
    import rclpy
    from rclpy.callback_groups import ReentrantCallbackGroup
    from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor
    from rclpy.node import Node
    from lifecycle_msgs.msg import State, Transition, TransitionDescription
    from lifecycle_msgs.srv import ChangeState, GetAvailableTransitions, GetState
    name, mode = sys.argv[1], sys.argv[2]
    rclpy.init()
    node = Node(name, start_parameter_services=False)
    now = {"id": 1, "label": "unconfigured"}
    def get_state(req, res):
        res.current_state = State(id=now["id"], label=now["label"])
        return res
    def available(req, res):
        if now["id"] == 1:
            res.available_transitions = [TransitionDescription(
                transition=Transition(id=1, label="configure"),
                start_state=State(id=1, label="unconfigured"),
                goal_state=State(id=10, label="configuring"))]
        return res
    def change(req, res):
        if mode == "apply":
            now.update(id=2, label="inactive")
        print("change request", req.transition.id, req.transition.label, flush=True)
        threading.Event().wait()   # never answers
    group = ReentrantCallbackGroup()
    for srv, service, cb in ((GetState, "get_state", get_state),
                             (GetAvailableTransitions, "get_available_transitions", available),
                             (ChangeState, "change_state", change)):
        node.create_service(srv, f"~/{service}", cb, callback_group=group)
    print("up", flush=True)
    ex = MultiThreadedExecutor(num_threads=4)
    ex.add_node(node)
    try:
        ex.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
""")

#: --timeout of the functional calls: generous, so that a loaded machine passes
SLOW_OK = "60"
#: bound of one whole `redres lifecycle` process (start-up included) in these tests
PROC_TIMEOUT_S = 240.0
#: how long a negative call waits for a node that is in the graph (its services never
#: come) or `nodes` looks: long enough for discovery of a node past its start-up (3 s
#: announcements) on a loaded machine
SEEN_S = "15"


def _args(args: list[str]) -> list[str]:
    """`lifecycle VERB ...` with a generous --timeout unless the call gives one."""
    if args[1:2] != ["nodes"] and "--timeout" not in args:
        args = [*args, "--timeout", SLOW_OK]
    return args


def _redres_many(env: dict[str, str], calls: list[list[str]]
                 ) -> list[subprocess.CompletedProcess[str]]:
    """Run `redres ARGS` for each call at once, each with the test's timeouts."""
    return redres_many(env, [_args(args) for args in calls], PROC_TIMEOUT_S)


def _redres(env: dict[str, str], *args: str) -> subprocess.CompletedProcess[str]:
    return _redres_many(env, [list(args)])[0]


def _one_line(r: subprocess.CompletedProcess[str]) -> str:
    assert r.stderr.count("\n") == 1 and "Traceback" not in r.stderr, r.stderr
    return r.stderr.strip()


def _start(procs: Procs, name: str, cmd: list[str], env: dict[str, str]):
    child = procs.start(name, cmd, env)
    wait_until(lambda: "up" in child.stdout() or child.poll() is not None, 60, f"{name} up")
    assert child.poll() is None, child.logs()
    return child


@pytest.fixture(scope="module")
def stub(tmp_path_factory):
    with domain() as dom, Procs(tmp_path_factory.mktemp("lcstub")) as procs:
        env = ros_env(dom)
        yield env, _start(procs, "stub", python_child(STUB), env)


def test_drive_a_lifecycle_node(stub):
    """get, set by label and by id, list: each state as the node itself reports it (its
    callbacks' lines); a transition its state does not offer is refused (exit 2) and
    leaves it where it was."""
    env, child = stub
    node = "/redres_lc_stub"

    def state() -> str:
        r = _redres(env, "lifecycle", "get", node)
        assert r.returncode == ExitCode.OK, r.stderr
        return r.stdout.strip()

    assert state() == "unconfigured [1]"
    r = _redres(env, "lifecycle", "list", node)
    assert r.returncode == ExitCode.OK, r.stderr
    assert "- configure [1]\n\tStart: unconfigured\n" in r.stdout, r.stdout
    assert "- shutdown [5]" in r.stdout and "activate" not in r.stdout, r.stdout

    r = _redres(env, "lifecycle", "set", "redres_lc_stub", "configure")
    assert (r.returncode, r.stdout.strip()) == (ExitCode.OK, "Transitioning successful"), \
        r.stderr
    assert f"{node[1:]} on_configure from unconfigured" in child.stdout(), child.logs()
    assert state() == "inactive [2]"
    r = _redres(env, "lifecycle", "list", node)
    assert "- activate [3]\n\tStart: inactive\n" in r.stdout, r.stdout
    assert "- cleanup [2]" in r.stdout and "- shutdown [6]" in r.stdout, r.stdout

    r = _redres(env, "lifecycle", "set", node, "activate")
    assert (r.returncode, r.stdout.strip()) == (ExitCode.OK, "Transitioning successful"), \
        r.stderr
    assert f"{node[1:]} on_activate from inactive" in child.stdout(), child.logs()
    assert state() == "active [3]"

    r = _redres(env, "lifecycle", "set", node, "configure")
    assert r.returncode == ExitCode.USAGE, (r.stdout, r.stderr)
    line = _one_line(r)
    assert line.startswith("Transitioning failed: ") and node in line, line
    assert "'configure'" in line and "active [3]" in line, line
    assert "deactivate [4]" in line and "shutdown [7]" in line, line   # what is offered
    assert child.stdout().count("on_configure") == 1, child.logs()
    assert state() == "active [3]"

    r = _redres(env, "lifecycle", "set", node, "4")          # deactivate, by id
    assert r.returncode == ExitCode.OK, r.stderr
    assert f"{node[1:]} on_deactivate from active" in child.stdout(), child.logs()
    assert state() == "inactive [2]"
    assert child.poll() is None, child.logs()


def test_a_failing_transition_exits_1_naming_node_and_transition(stub):
    env, child = stub
    r = _redres(env, "lifecycle", "set", "/redres_lc_failing", "configure")
    assert r.returncode == ExitCode.FAILURE, (r.stdout, r.stderr)
    line = _one_line(r)
    assert line.startswith("Transitioning failed: /redres_lc_failing "), line
    assert "'configure' [1]" in line and "now in state unconfigured [1]" in line, line
    assert "redres_lc_failing on_configure from unconfigured" in child.stdout()


@pytest.mark.parametrize("transition", ["fly", "Configure", "-1", "300", ""])
def test_an_unknown_transition_exits_2(stub, transition):
    """Refused before any ROS (so no node is waited for), one line naming it."""
    env, _ = stub
    r = _redres(env, "lifecycle", "set", "/redres_lc_stub", transition)
    assert r.returncode == ExitCode.USAGE, (r.stdout, r.stderr)
    assert _one_line(r).startswith(f"redres lifecycle: error: unknown transition "
                                   f"'{transition}'"), r.stderr


@pytest.mark.parametrize(("args", "needle"), [
    (["get", "/bad-name"], "invalid node name '/bad-name'"),
    (["set", "1node", "activate"], "invalid node name '1node'"),
    (["get", "/redres_lc_stub", "--timeout", "inf"], "--timeout"),
    (["list", "/redres_lc_stub", "--timeout", "0"], "--timeout"),
    (["nodes", "--spin-time", "nan"], "--spin-time"),
])
def test_bad_input_exits_2(stub, args, needle):
    env, _ = stub
    r = _redres(env, "lifecycle", *args)
    assert r.returncode == ExitCode.USAGE, (args, r.stderr)
    assert needle in r.stderr and "Traceback" not in r.stderr, (args, r.stderr)
    assert r.stderr.strip().splitlines()[-1].startswith("redres lifecycle"), r.stderr


def test_absent_plain_and_the_nodes_list(stub):
    """A node that does not exist: exit 1 within its --timeout naming it and the service
    waited for; a plain node: in the graph, without get_state (is it a lifecycle node?);
    `nodes` lists the lifecycle nodes only. Run at once: each mostly waits."""
    env, _ = stub
    dom = env["ROS_DOMAIN_ID"]
    absent, plain, nodes = _redres_many(env, [
        ["lifecycle", "set", "/redres_lc_absent", "activate", "--timeout", "1"],
        ["lifecycle", "get", "/redres_lc_plain", "--timeout", SEEN_S],
        ["lifecycle", "nodes", "--spin-time", SEEN_S]])
    assert absent.returncode == ExitCode.FAILURE, (absent.stdout, absent.stderr)
    line = _one_line(absent)
    assert f"node /redres_lc_absent not found in ROS_DOMAIN_ID={dom} (waited 1 s" in line
    assert "/redres_lc_absent/get_available_transitions" in line, line
    assert plain.returncode == ExitCode.FAILURE, (plain.stdout, plain.stderr)
    assert (f"node /redres_lc_plain is in ROS_DOMAIN_ID={dom} but /redres_lc_plain/get_state"
            f" did not appear within {SEEN_S} s (is it a lifecycle node?)") in plain.stderr, \
        plain.stderr
    assert nodes.returncode == ExitCode.OK, nodes.stderr
    assert nodes.stdout.splitlines() == ["/redres_lc_failing", "/redres_lc_stub"], nodes.stdout


def test_a_change_whose_answer_is_lost(tmp_path):
    """The node reached the goal but its answer never came: get_state shows it, reported
    done (exit 0, a warning); one that did not: exit 1 naming the service and the state
    get_state shows. change_state is sent once only."""
    with domain() as dom, Procs(tmp_path) as procs:
        env = ros_env(dom)
        applied = _start(procs, "apply", python_child(LOSSY) + ["redres_lc_applied", "apply"],
                         env)
        dropped = _start(procs, "drop", python_child(LOSSY) + ["redres_lc_dropped", "drop"],
                         env)
        ok, lost = _redres_many(env, [
            ["lifecycle", "set", "/redres_lc_applied", "configure", "--service-timeout", "5"],
            ["lifecycle", "set", "/redres_lc_dropped", "configure", "--service-timeout", "5"]])
        assert ok.returncode == ExitCode.OK, (ok.stdout, ok.stderr)
        assert ok.stdout.strip() == "Transitioning successful", ok.stdout
        assert ("the answer of /redres_lc_applied/change_state was lost; "
                "/redres_lc_applied/get_state shows inactive [2]") in ok.stderr, ok.stderr
        assert lost.returncode == ExitCode.FAILURE, (lost.stdout, lost.stderr)
        line = _one_line(lost)
        assert "no answer from /redres_lc_dropped/change_state within 5 s" in line, line
        assert "/redres_lc_dropped/get_state shows unconfigured [1]" in line, line
        for child in (applied, dropped):
            assert child.stdout().count("change request 1 configure") == 1, child.logs()


def test_the_watchdog_names_the_command():
    """The shared watchdog (redres_cli.nodeclient) ends a step that does not return with
    one line naming `redres lifecycle`."""
    prog = textwrap.dedent("""
        import time
        from redres_cli.nodeclient import Watchdog
        w = Watchdog("redres lifecycle")
        w.step("the answer of /redres_x/get_state", 0.2)
        time.sleep(600)
    """)
    r = subprocess.run([sys.executable, "-c", prog], capture_output=True, text=True,
                       timeout=PROC_TIMEOUT_S)
    assert r.returncode == ExitCode.FAILURE, r.stderr
    assert r.stderr == ("redres lifecycle: error: the answer of /redres_x/get_state did not "
                        "end within 0.2 s\n"), r.stderr
