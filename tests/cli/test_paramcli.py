"""`redres param get|set|list|describe` against real running nodes, each test module on
its own ROS_DOMAIN_ID.

Targets: a tiny ad-hoc rclpy node with a redres-like parameter surface (always), the real
`redres_controller` started alone from a params file (when it exists), and nodes that do
not answer (alive in the graph, never spinning; answering all but set_parameters). After
the refused sets the node must still be alive and keep its old value.

Exit codes (the one table, redres_core.errors.ExitCode): bad input (a malformed node name
or timeout, an undeclared parameter, a value the node refuses) 2; a node that does not
answer 1, naming the node and the service. Every wait has a deadline (--timeout): the
commands here must end, each bounded by the subprocess timeout (a generous deadline, not a
speed target); functional calls pass a generous --timeout so that a loaded machine passes.
"""

from __future__ import annotations

import subprocess
import sys
import textwrap

import pytest
import rosutil
from rosutil import (
    BIN,
    Procs,
    domain,
    python_child,
    redres_many,
    ros_env,
    strip_dds,
    wait_until,
)

from redres_core.errors import ExitCode

STUB = textwrap.dedent("""
    import math, signal, sys
    import rclpy
    from rclpy.node import Node
    from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor, ParameterType
    from rcl_interfaces.msg import SetParametersResult
    rclpy.init()
    node = Node("redres_stub")
    node.declare_parameter("k", 2.0, ParameterDescriptor(
        type=ParameterType.PARAMETER_DOUBLE, description="weighting exponent [-]",
        floating_point_range=[FloatingPointRange(from_value=-100.0, to_value=100.0)]))
    node.declare_parameter("kp", [400.0, 400.0], ParameterDescriptor(
        type=ParameterType.PARAMETER_DOUBLE_ARRAY, description="gains"))
    node.declare_parameter("pinv", "robust", ParameterDescriptor(
        type=ParameterType.PARAMETER_STRING, additional_constraints="one of: robust, literal"))
    node.declare_parameter("dt", 0.001, ParameterDescriptor(
        type=ParameterType.PARAMETER_DOUBLE, read_only=True, description="step [s]"))
    def check(params):
        for p in params:
            if p.name == "pinv" and p.value not in ("robust", "literal"):
                return SetParametersResult(successful=False,
                                           reason="pinv must be robust or literal")
            if p.name == "kp" and not all(math.isfinite(x) for x in p.value):
                return SetParametersResult(successful=False, reason="kp must be finite")
        return SetParametersResult(successful=True)
    node.add_on_set_parameters_callback(check)
    print("up", flush=True)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        pass
    print("k at exit", node.get_parameter("k").value, flush=True)
""")


#: --timeout of the functional calls: generous, so that a loaded machine passes
SLOW_OK = "60"
#: bound of one whole `redres param` process (start-up included) in these tests
PROC_TIMEOUT_S = 240.0


def _with_timeout(args: tuple[str, ...] | list[str]) -> list[str]:
    """`param VERB ...` with a generous --timeout unless the call gives one."""
    args = list(args)
    if args[:1] == ["param"] and "--timeout" not in args:
        args += ["--timeout", SLOW_OK]
    return args


def _redres(env: dict[str, str], *args: str, timeout: float = PROC_TIMEOUT_S
            ) -> subprocess.CompletedProcess[str]:
    """Run `redres ARGS`; Fast DDS's own log lines (it prints SHM-port complaints on
    stdout when other participants hold stale ports) are dropped from stdout/stderr."""
    r = subprocess.run([str(BIN / "redres"), *_with_timeout(args)], env=env,
                       capture_output=True, text=True, timeout=timeout)
    r.stdout = strip_dds(r.stdout)
    r.stderr = strip_dds(r.stderr)
    return r


@pytest.fixture(scope="module")
def stub(tmp_path_factory):
    with domain() as dom, Procs(tmp_path_factory.mktemp("paramstub")) as procs:
        env = ros_env(dom)
        child = procs.start("stub", python_child(STUB), env)
        wait_until(lambda: "up" in child.stdout() or child.poll() is not None, 20, "stub up")
        assert child.poll() is None, child.logs()
        yield env, child


def test_get_set_describe_list_stub(stub):
    env, child = stub
    node = "/redres_stub"
    get, get_hidden, desc_k, desc_dt, lst = _redres_many(env, [
        ["param", "get", node, "k"], ["param", "get", "redres_stub", "k", "--hide-type"],
        ["param", "describe", node, "k"], ["param", "describe", node, "dt"],
        ["param", "list", node, "--param-type"]])
    assert get.returncode == 0, get.stderr
    assert get.stdout.strip() == "Double value is: 2.0"
    assert get_hidden.stdout.strip() == "2.0"
    assert desc_k.returncode == 0, desc_k.stderr
    assert "Parameter name: k" in desc_k.stdout and "Type: double" in desc_k.stdout
    assert "Min value: -100.0" in desc_k.stdout and "Max value: 100.0" in desc_k.stdout
    assert "Read only: true" in desc_dt.stdout
    assert lst.returncode == 0, lst.stderr
    lines = lst.stdout.splitlines()
    assert "  k (type: double)" in lines and "  dt (type: double)" in lines
    assert "  use_sim_time (type: boolean)" in lines

    # an integer for a double is converted (ros2 param set would send an INTEGER, which
    # rclpy refuses for a double parameter); a list of integers for a double array too
    set_k, set_kp = _redres_many(env, [["param", "set", node, "k", "1"],
                                       ["param", "set", node, "kp", "[100, 200.5]"]])
    assert (set_k.returncode, set_k.stdout.strip()) == (0, "Set parameter successful"), \
        set_k.stderr
    assert set_kp.returncode == 0, set_kp.stderr
    get_k, get_kp = _redres_many(env, [["param", "get", node, "k"],
                                       ["param", "get", node, "kp"]])
    assert get_k.stdout.strip() == "Double value is: 1.0"
    assert get_kp.stdout.strip() == "Double values are: [100.0, 200.5]"


REFUSED = [
    ("k", "1000", "out of range"),
    ("k", "nan", "out of range"),
    ("k", ".nan", "out of range"),
    ("k", "hello", "Wrong parameter type"),
    ("k", "true", "Wrong parameter type"),
    ("dt", "0.01", "read-only"),
    ("pinv", "fancy", "pinv must be robust or literal"),
    ("nope", "1", "not declared"),
]


def _redres_many(env: dict[str, str], calls: list[list[str]],
                 timeout: float = PROC_TIMEOUT_S) -> list[subprocess.CompletedProcess[str]]:
    """Run several `redres` commands at once, each with the test's timeouts."""
    return redres_many(env, [_with_timeout(args) for args in calls], timeout)


def test_refused_sets_stub(stub):
    """Out of range, NaN, wrong type, read-only, refused by the node's callback, unknown:
    each refused with the node's reason, exit 2 (bad input); the node lives on, k
    unchanged."""
    env, child = stub
    before = _redres(env, "param", "get", "/redres_stub", "k").stdout
    results = _redres_many(env, [["param", "set", "/redres_stub", name, value]
                                 for name, value, _ in REFUSED])
    for (name, value, reason), r in zip(REFUSED, results):
        assert r.returncode == ExitCode.USAGE, (name, value, r.stdout, r.stderr)
        assert r.stderr.startswith("Setting parameter failed: "), (name, value, r.stderr)
        assert reason.lower() in r.stderr.lower(), (name, value, r.stderr)
        assert "Traceback" not in r.stderr
    assert child.poll() is None, child.logs()
    assert _redres(env, "param", "get", "/redres_stub", "k").stdout == before


def test_node_not_found(stub):
    """Exit 1 naming the node, the domain, the service waited for and the nodes seen."""
    env, _ = stub
    r = _redres(env, "param", "get", "/no_such_node", "k", "--timeout", "1")
    assert r.returncode == ExitCode.FAILURE
    assert f"node /no_such_node not found in ROS_DOMAIN_ID={env['ROS_DOMAIN_ID']}" in r.stderr
    assert "/no_such_node/get_parameters" in r.stderr, r.stderr
    assert r.stderr.count("\n") == 1 and "Traceback" not in r.stderr


def test_get_undeclared(stub):
    env, _ = stub
    r = _redres(env, "param", "get", "/redres_stub", "nope")
    assert r.returncode == ExitCode.USAGE and "not declared" in r.stderr, r.stderr


@pytest.mark.parametrize(("args", "needle"), [
    (["get", "/bad-name", "k"], "invalid node name '/bad-name'"),
    (["set", "1node", "k", "1"], "invalid node name '1node'"),
    (["get", "/ns with space/n", "k"], "invalid node name"),
    (["get", "/redres_stub", "k", "--timeout", "inf"], "--timeout"),
    (["get", "/redres_stub", "k", "--timeout", "0"], "--timeout"),
    (["get", "/redres_stub", "k", "--timeout", "nan"], "--timeout"),
    (["set", "/redres_stub", "k", "1", "--service-timeout", "-1"], "--service-timeout"),
    (["list", "/no_such_node", "--timeout", "1e400"], "--timeout"),
])
def test_bad_input_exits_2(stub, args, needle):
    """Bad input: exit 2 with one line naming the culprit; an endless --timeout refused
    (every wait ends), so none of these waits for a node."""
    env, _ = stub
    r = _redres(env, "param", *args)
    assert r.returncode == ExitCode.USAGE, (args, r.stderr)
    assert needle in r.stderr and "Traceback" not in r.stderr, (args, r.stderr)
    assert r.stderr.strip().splitlines()[-1].startswith("redres param"), r.stderr


# --- nodes that do not answer ------------------------------------------------------------
#: alive in the graph (its parameter services discovered), never spinning: no answer
MUTE = textwrap.dedent("""
    import time
    import rclpy
    from rclpy.node import Node
    rclpy.init()
    node = Node("redres_mute")
    node.declare_parameter("k", 2.0)
    print("up", flush=True)
    time.sleep(3600)
""")

#: answers describe_parameters and get_parameters; set_parameters applies the value
#: ("apply") or not ("drop") and never answers (as when rmw loses an answer)
LOSSY = textwrap.dedent("""
    import sys, threading
    import rclpy
    from rclpy.callback_groups import ReentrantCallbackGroup
    from rclpy.executors import MultiThreadedExecutor
    from rclpy.node import Node
    from rcl_interfaces.msg import ParameterDescriptor, ParameterType, ParameterValue
    from rcl_interfaces.srv import DescribeParameters, GetParameters, SetParameters
    name, mode = sys.argv[1], sys.argv[2]
    rclpy.init()
    node = Node(name, start_parameter_services=False)
    k = {"k": 2.0}
    group = ReentrantCallbackGroup()
    def describe(req, res):
        res.descriptors = [ParameterDescriptor(name=n, type=ParameterType.PARAMETER_DOUBLE)
                           for n in req.names if n in k]
        return res
    def get(req, res):
        res.values = [ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=k[n])
                      for n in req.names if n in k]
        return res
    def set_(req, res):
        if mode == "apply":
            for p in req.parameters:
                k[p.name] = p.value.double_value
        print("set request", flush=True)
        threading.Event().wait()   # never answers
    for srv, cb in ((DescribeParameters, describe), (GetParameters, get),
                    (SetParameters, set_)):
        node.create_service(srv, f"~/{srv.__name__[0].lower()}"
                            + "".join("_" + c.lower() if c.isupper() else c
                                      for c in srv.__name__[1:]), cb, callback_group=group)
    print("up", flush=True)
    ex = MultiThreadedExecutor(num_threads=4)
    ex.add_node(node)
    try:
        ex.spin()
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        pass
""")


def _start(procs: Procs, name: str, cmd: list[str], env: dict[str, str]):
    child = procs.start(name, cmd, env)
    wait_until(lambda: "up" in child.stdout() or child.poll() is not None, 60, f"{name} up")
    assert child.poll() is None, child.logs()
    return child


def test_a_node_that_does_not_answer_exits_1_naming_it(tmp_path):
    with domain() as dom, Procs(tmp_path) as procs:
        env = ros_env(dom)
        child = _start(procs, "mute", python_child(MUTE), env)
        get, set_ = _redres_many(env, [
            ["param", "get", "/redres_mute", "k", "--service-timeout", "3"],
            ["param", "set", "/redres_mute", "k", "1", "--service-timeout", "3"]])
        for r, service in ((get, "get_parameters"), (set_, "describe_parameters")):
            assert r.returncode == ExitCode.FAILURE, (r.stdout, r.stderr)
            assert f"no answer from /redres_mute/{service} within 3 s" in r.stderr, r.stderr
            assert r.stderr.count("\n") == 1 and "Traceback" not in r.stderr, r.stderr
        assert child.poll() is None


def test_a_set_whose_answer_is_lost(tmp_path):
    """The node applied the value but its answer never came: get_parameters shows it, the
    set is reported done (exit 0, a warning); a set that did not apply: exit 1 naming the
    service and what get_parameters shows. The set is sent once only."""
    with domain() as dom, Procs(tmp_path) as procs:
        env = ros_env(dom)
        applied = _start(procs, "apply", python_child(LOSSY) + ["redres_applied", "apply"],
                         env)
        dropped = _start(procs, "drop", python_child(LOSSY) + ["redres_dropped", "drop"],
                         env)
        ok, lost = _redres_many(env, [
            ["param", "set", "/redres_applied", "k", "1", "--service-timeout", "5"],
            ["param", "set", "/redres_dropped", "k", "1", "--service-timeout", "5"]])
        assert ok.returncode == ExitCode.OK, (ok.stdout, ok.stderr)
        assert ok.stdout.strip() == "Set parameter successful", ok.stdout
        assert "the answer of /redres_applied/set_parameters was lost" in ok.stderr, ok.stderr
        assert lost.returncode == ExitCode.FAILURE, (lost.stdout, lost.stderr)
        assert "no answer from /redres_dropped/set_parameters within 5 s" in lost.stderr
        assert "/redres_dropped/get_parameters shows k = 2.0" in lost.stderr, lost.stderr
        assert lost.stderr.count("\n") == 1, lost.stderr
        for child in (applied, dropped):
            assert child.stdout().count("set request") == 1, child.logs()


@pytest.mark.parametrize(("code", "want", "tail"), [
    (None, ExitCode.FAILURE, ""), (0, ExitCode.OK, " (after the result above)")])
def test_watchdog_ends_a_step_that_does_not_return(code, want, tail):
    """A step (a call inside ROS 2 that never returns, here a sleep) outliving its deadline
    ends the process with one line naming it."""
    prog = textwrap.dedent(f"""
        import time
        from redres_cli.cmd_paramcli import _Watchdog
        w = _Watchdog()
        w.code = {code!r}
        w.step("the answer of /redres_x/get_parameters", 0.2)
        time.sleep(600)
    """)
    r = subprocess.run([sys.executable, "-c", prog], capture_output=True, text=True,
                       timeout=PROC_TIMEOUT_S)
    assert r.returncode == want, r.stderr
    assert r.stderr == ("redres param: error: the answer of /redres_x/get_parameters did "
                        f"not end within 0.2 s{tail}\n"), r.stderr


def test_the_client_publishes_nothing_on_the_graph(stub):
    """While `redres param` waits, its node has no publisher of its own on the graph's
    topics (its parameter events go to a hidden topic): a recorder sees nothing of it."""
    from nodeharness import Harness

    env, _ = stub
    p = subprocess.Popen([str(BIN / "redres"), "param", "get", "/redres_absent", "k",
                          "--timeout", "120"], env=env, text=True,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        with Harness(int(env["ROS_DOMAIN_ID"]), "redres_test_graph_watch") as h:
            seen: list[list[str]] = []

            def found() -> bool:
                # the client's service endpoints are announced after the node's own
                # publishers (one ordered discovery stream): seeing them, we see those
                for name, ns in h.node.get_node_names_and_namespaces():
                    if name.startswith("redres_param_") and \
                            h.node.get_client_names_and_types_by_node(name, ns):
                        seen.append([t for t, _ in
                                     h.node.get_publisher_names_and_types_by_node(name, ns)])
                        return True
                return False

            h.spin_until(found, 120, "the client node's endpoints")
            topics = seen[-1]
    finally:
        p.kill()
        p.communicate()
    assert all(t.startswith("/_") for t in topics), topics


# --- the real controller ---------------------------------------------------------------
@pytest.fixture(scope="module")
def controller(tmp_path_factory):
    if not rosutil.have_node_executables():
        pytest.skip("node executables not installed yet")
    from redres_core.params import load_scenario, to_params_yaml

    tmp = tmp_path_factory.mktemp("paramctl")
    params = load_scenario(rosutil.REPO / "config" / "linear.yaml")
    pfile = tmp / "params.yaml"
    pfile.write_text(to_params_yaml(params, use_sim_time=True), encoding="utf-8")
    with domain() as dom, Procs(tmp) as procs:
        env = ros_env(dom, {"REDRES_STATS_DIR": str(tmp)})
        child = procs.start("controller", [str(BIN / "redres_controller"), "--ros-args",
                                           "--params-file", str(pfile)], env)
        r = _redres(env, "param", "get", "/redres_controller", "k", "--timeout", "20")
        assert r.returncode == 0, (r.stderr, child.logs())
        yield env, child
        rc = procs.stop(child)
        assert rc == 0, child.logs()


def test_real_controller(controller):
    env, child = controller
    r = _redres(env, "param", "get", "/redres_controller", "k")
    assert r.stdout.strip() == "Double value is: 2.0", r.stderr
    r = _redres(env, "param", "set", "/redres_controller", "k", "1")
    assert (r.returncode, r.stdout.strip()) == (0, "Set parameter successful"), r.stderr
    assert _redres(env, "param", "get", "/redres_controller", "k").stdout.strip() == \
        "Double value is: 1.0"
    r = _redres(env, "param", "describe", "/redres_controller", "k")
    assert "Min value: -100.0" in r.stdout, r.stdout
    refused = (("k", "1000"), ("k", "nan"), ("k", "abc"), ("gravity", "false"),
               ("pinv", "fancy"), ("kp", "[1.0]"))
    results = _redres_many(env, [["param", "set", "/redres_controller", name, value]
                                 for name, value in refused])
    for (name, value), r in zip(refused, results):
        assert r.returncode == ExitCode.USAGE, (name, value, r.stdout, r.stderr)
        assert r.stderr.startswith("Setting parameter failed: ") and len(r.stderr) > 28, \
            (name, value, r.stderr)
    assert child.poll() is None, child.logs()
    assert _redres(env, "param", "get", "/redres_controller", "k").stdout.strip() == \
        "Double value is: 1.0"
