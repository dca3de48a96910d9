"""`redres param get|set|list|describe` against real running nodes, each test module on
its own ROS_DOMAIN_ID.

Two targets: a tiny ad-hoc rclpy node with a redres-like parameter surface (always), and
the real `redres_controller` started alone from a params file (when it exists). After the
refused sets the node must still be alive and keep its old value.
"""

from __future__ import annotations

import subprocess
import textwrap
import time

import pytest
import rosutil
from rosutil import BIN, Procs, domain, python_child, ros_env, wait_until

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


def _redres(env: dict[str, str], *args: str, timeout: float = 30.0
            ) -> subprocess.CompletedProcess[str]:
    """Run `redres ARGS`; Fast DDS's own log lines (it prints SHM-port complaints on
    stdout when other participants hold stale ports) are dropped from stdout/stderr."""
    r = subprocess.run([str(BIN / "redres"), *args], env=env, capture_output=True,
                       text=True, timeout=timeout)
    r.stdout = _strip_dds(r.stdout)
    r.stderr = _strip_dds(r.stderr)
    return r


def _strip_dds(text: str) -> str:
    return "".join(line for line in text.splitlines(keepends=True)
                   if "RTPS_" not in line and "\x1b[" not in line)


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


def _redres_many(env: dict[str, str], calls: list[list[str]], timeout: float = 60.0
                 ) -> list[subprocess.CompletedProcess[str]]:
    """Run several `redres` commands at once (each one mostly waits for discovery)."""
    procs = [subprocess.Popen([str(BIN / "redres"), *args], env=env, text=True,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE)
             for args in calls]
    out = []
    try:
        for args, p in zip(calls, procs):
            so, se = p.communicate(timeout=timeout)
            out.append(subprocess.CompletedProcess(args, p.returncode, _strip_dds(so),
                                                   _strip_dds(se)))
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()
    return out


def test_refused_sets_stub(stub):
    """Out of range, NaN, wrong type, read-only, refused by the node's callback, unknown:
    each refused with the node's reason, exit 1; the node lives on, k unchanged."""
    env, child = stub
    before = _redres(env, "param", "get", "/redres_stub", "k").stdout
    results = _redres_many(env, [["param", "set", "/redres_stub", name, value]
                                 for name, value, _ in REFUSED])
    for (name, value, reason), r in zip(REFUSED, results):
        assert r.returncode == 1, (name, value, r.stdout, r.stderr)
        assert r.stderr.startswith("Setting parameter failed: "), (name, value, r.stderr)
        assert reason.lower() in r.stderr.lower(), (name, value, r.stderr)
        assert "Traceback" not in r.stderr
    assert child.poll() is None, child.logs()
    assert _redres(env, "param", "get", "/redres_stub", "k").stdout == before


def test_node_not_found(stub):
    env, _ = stub
    t0 = time.monotonic()
    r = _redres(env, "param", "get", "/no_such_node", "k", "--timeout", "1")
    assert r.returncode == 1
    assert f"node /no_such_node not found in ROS_DOMAIN_ID={env['ROS_DOMAIN_ID']}" in r.stderr
    assert r.stderr.count("\n") == 1 and "Traceback" not in r.stderr
    assert time.monotonic() - t0 < 15


def test_get_undeclared(stub):
    env, _ = stub
    r = _redres(env, "param", "get", "/redres_stub", "nope")
    assert r.returncode == 1 and "not declared" in r.stderr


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
        assert r.returncode == 1, (name, value, r.stdout, r.stderr)
        assert r.stderr.startswith("Setting parameter failed: ") and len(r.stderr) > 28, \
            (name, value, r.stderr)
    assert child.poll() is None, child.logs()
    assert _redres(env, "param", "get", "/redres_controller", "k").stdout.strip() == \
        "Double value is: 1.0"
