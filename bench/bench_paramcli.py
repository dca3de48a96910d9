#!/usr/bin/env python3
"""How long ``redres param set`` takes against a running node, and what bounds it.

Every figure is the wall time of a whole process, from its start to its exit (what a user
waiting in a shell sees), median of ``--repeat`` runs (min and max shown), all in this one
run, on a leased ROS_DOMAIN_ID with localhost discovery. The target node runs with
``redres launch``'s Fast DDS profile, as the launched nodes do.

``cli first``
    ``redres param set NODE k 1`` as the first client a node meets, :data:`FIRST_AFTER_S`
    after it started (past its initial discovery announcements, as during a run); a new
    node per repetition.
``cli repeated``
    the same command again and again against one node that has met clients before.
``cli, Fast DDS defaults``
    the CLI with a user profile that sets nothing (it then does not apply the launch
    profile to itself): what that profile brings on the client's side.
``cli, node announcing every 0.5 s``
    the node's profile plus a participant announcement period of :data:`ANNOUNCE_S`
    (Fast DDS's default is 3 s): a candidate change of the launch profile.
``bare rclpy``
    the baseline: a Python process that imports rclpy, creates a node, one client of
    ``NODE/set_parameters``, polls until it is ready, sends the request, waits for the
    answer and shuts down (no describe, no type conversion, no CLI).
``python + import rclpy``
    the floor: interpreter start-up and ``import rclpy`` alone.

``--other PYTHONPATH`` adds rows of another copy of the tools, e.g. the last commit's:
``git archive HEAD ros_ws/src/redres_cli ros_ws/src/redres_core | tar -x -C /tmp/old``,
then ``--other /tmp/old/ros_ws/src/redres_cli:/tmp/old/ros_ws/src/redres_core``.

The target is a tiny rclpy node with a double parameter ``k`` (``--target stub``, the
default) or the real ``redres_controller`` started alone from ``config/linear.yaml``
(``--target controller``; its readiness is probed with ``redres param get``, so its
"first" client is the second). Prints figures and ratios; asserts nothing. About 3 min
with the default ``--repeat 5``. On a loaded machine every figure grows: compare ratios.
"""

from __future__ import annotations

import argparse
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import textwrap
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import TypeVar

T = TypeVar("T")
REPO = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
#: bound of one measured process [s] (a hang shows as a failure, not as a figure)
PROC_TIMEOUT_S = 120.0
#: a "first" client comes this long after the node started [s]: past the launch
#: profile's initial announcements (30 x 100 ms), as during a run
FIRST_AFTER_S = 4.0
#: the participant announcement period of the candidate node profile [s]
ANNOUNCE_S = 0.5

STUB = textwrap.dedent("""
    import rclpy
    from rclpy.node import Node
    rclpy.init()
    node = Node("redres_stub")
    node.declare_parameter("k", 2.0)
    print("up", flush=True)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        pass
""")

BARE = textwrap.dedent("""
    import sys, time
    import rclpy
    from rclpy.node import Node
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters
    target = sys.argv[1]
    rclpy.init()
    node = Node("bench_bare_client")
    client = node.create_client(SetParameters, f"{target}/set_parameters")
    deadline = time.monotonic() + 60
    while not client.service_is_ready():
        if time.monotonic() > deadline:
            sys.exit("no service")
        time.sleep(0.01)
    value = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=1.0)
    request = SetParameters.Request(parameters=[Parameter(name="k", value=value)])
    future = client.call_async(request)
    rclpy.spin_until_future_complete(node, future, timeout_sec=60)
    ok = future.done() and future.result().results[0].successful
    node.destroy_node()
    rclpy.try_shutdown()
    sys.exit(0 if ok else 1)
""")

#: a Fast DDS profile file that changes nothing (the library's defaults)
PLAIN_PROFILE = """<?xml version="1.0" encoding="UTF-8" ?>
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="plain" is_default_profile="true"><rtps/></participant>
</profiles>
"""


def env_for(domain_id: int, extra: dict[str, str] | None = None) -> dict[str, str]:
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(domain_id)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.pop("FASTRTPS_DEFAULT_PROFILES_FILE", None)
    env.pop("FASTDDS_DEFAULT_PROFILES_FILE", None)
    env["PYTHONUNBUFFERED"] = "1"
    env.update(extra or {})
    return env


@contextmanager
def leased_domain() -> Iterator[int]:
    from redres_cli.domains import lease_free_domain

    lease = lease_free_domain()
    try:
        yield int(lease.domain_id)
    finally:
        lease.release()


@contextmanager
def running_target(target: str, env: dict[str, str], tmp: Path) -> Iterator[str]:
    """Start the target node; yield its name once it is up; stop it."""
    if target == "stub":
        cmd, name = [sys.executable, "-c", STUB], "/redres_stub"
    else:
        from redres_core.params import load_scenario, to_params_yaml

        pfile = tmp / "params.yaml"
        pfile.write_text(to_params_yaml(load_scenario(REPO / "config" / "linear.yaml"),
                                        use_sim_time=True), encoding="utf-8")
        cmd = [str(BIN / "redres_controller"), "--ros-args", "--params-file", str(pfile)]
        name = "/redres_controller"
    log = tmp / f"{target}.log"
    with open(log, "wb") as fh:
        proc = subprocess.Popen(cmd, env=env, stdout=fh, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL, start_new_session=True)
    try:
        ready = (lambda: "up" in log.read_text(errors="replace")) if target == "stub" \
            else (lambda: _cli_ok(name, env))
        deadline = time.monotonic() + 60
        while not ready():
            if proc.poll() is not None or time.monotonic() > deadline:
                raise SystemExit(f"{target} did not come up: {log.read_text()[-2000:]}")
            time.sleep(0.05)
        yield name
    finally:
        with _suppress():
            os.killpg(proc.pid, signal.SIGINT)
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            with _suppress():
                os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(10)


@contextmanager
def _suppress() -> Iterator[None]:
    try:
        yield
    except (ProcessLookupError, PermissionError):
        pass


def _cli_ok(node: str, env: dict[str, str]) -> bool:
    r = subprocess.run([str(BIN / "redres"), "param", "get", node, "k", "--timeout", "30"],
                       env=env, capture_output=True, timeout=PROC_TIMEOUT_S)
    return r.returncode == 0


def timed(cmd: Sequence[str], env: dict[str, str]) -> float:
    """Wall time [s] of one process; SystemExit if it fails."""
    t0 = time.perf_counter()
    r = subprocess.run(list(cmd), env=env, capture_output=True, text=True,
                       timeout=PROC_TIMEOUT_S, stdin=subprocess.DEVNULL)
    dt = time.perf_counter() - t0
    if r.returncode != 0:
        shown = " ".join(a if len(a) < 80 else "<program>" for a in cmd)
        raise SystemExit(f"{shown} exited {r.returncode}: {r.stderr[-1500:]}")
    return dt


def cli_set(node: str) -> list[str]:
    return [str(BIN / "redres"), "param", "set", node, "k", "1"]


def row(label: str, xs: Sequence[float]) -> tuple[str, float]:
    med = statistics.median(xs)
    print(f"  {label:<34} median {med:6.3f} s   min {min(xs):6.3f}   max {max(xs):6.3f}"
          f"   (n = {len(xs)})", flush=True)
    return label, med


def rotated(items: Sequence[T], i: int) -> list[T]:
    """``items`` rotated by ``i``: each variant runs first, second, ... in turn (a run's
    time depends on what ran just before it: the order must not favour one variant)."""
    k = i % len(items) if items else 0
    return list(items[k:]) + list(items[:k])


def node_profiles(tmp: Path) -> dict[str, Path]:
    """Fast DDS profiles of the target node: ``launch`` as ``redres launch`` gives its
    nodes; ``announce`` the same plus a participant announcement every
    :data:`ANNOUNCE_S` (instead of Fast DDS's 3 s): a candidate for the launch profile."""
    from redres_cli.launcher import DDS_PROFILE_XML

    assert "</initialAnnouncements>" in DDS_PROFILE_XML
    announce = DDS_PROFILE_XML.replace(
        "</initialAnnouncements>",
        "</initialAnnouncements>\n          <leaseAnnouncement><sec>0</sec><nanosec>"
        f"{int(ANNOUNCE_S * 1e9)}</nanosec></leaseAnnouncement>", 1)
    out = {}
    for name, xml in (("launch", DDS_PROFILE_XML), ("announce", announce)):
        out[name] = tmp / f"node_{name}.xml"
        out[name].write_text(xml, encoding="utf-8")
    return out


def measure(target: str, repeat: int, tmp: Path, other: str | None) -> dict[str, float]:
    plain = tmp / "plain_profile.xml"
    plain.write_text(PLAIN_PROFILE, encoding="utf-8")
    profiles = node_profiles(tmp)
    medians: dict[str, float] = {}

    def add(label: str, xs: Sequence[float]) -> None:
        medians[label] = row(label, xs)[1]

    def node_env(dom: int, profile: str) -> dict[str, str]:
        return env_for(dom, {"FASTRTPS_DEFAULT_PROFILES_FILE": str(profiles[profile])})

    #: (label, the node's profile, the CLI's extra environment)
    variants: list[tuple[str, str, dict[str, str] | None]] = [
        ("cli", "launch", None),
        ("cli, Fast DDS defaults", "launch", {"FASTRTPS_DEFAULT_PROFILES_FILE": str(plain)}),
        (f"cli, node announcing every {ANNOUNCE_S:g} s", "announce", None)]
    if other:
        variants.append(("cli, --other", "launch", {"PYTHONPATH": other}))

    print(f"redres param set against a running {target} (launch DDS profile), {repeat} runs "
          f"each ({os.cpu_count()} CPUs, load {os.getloadavg()[0]:.1f})", flush=True)
    add("python + import rclpy", [timed([sys.executable, "-c", "import rclpy"], env_for(0))
                                  for _ in range(repeat)])

    first: dict[str, list[float]] = {label: [] for label, _, _ in variants}
    for i in range(repeat):
        for label, profile, extra in rotated(variants, i):
            with leased_domain() as dom, running_target(target, node_env(dom, profile),
                                                        tmp) as node:
                time.sleep(FIRST_AFTER_S)   # past its initial announcements, as mid-run
                first[label].append(timed(cli_set(node), env_for(dom, extra)))
    for label, _, _ in variants:
        add(f"{label} first", first[label])

    again: dict[str, list[float]] = {label: [] for label, _, _ in variants}
    bare: list[float] = []
    for profile in ("launch", "announce"):
        with leased_domain() as dom, running_target(target, node_env(dom, profile),
                                                    tmp) as node:
            time.sleep(FIRST_AFTER_S)
            timed(cli_set(node), env_for(dom))  # the node has met a client
            runs: list[tuple[str, list[str], dict[str, str] | None]] = [
                (label, cli_set(node), extra) for label, p, extra in variants if p == profile]
            if profile == "launch":
                runs.append(("bare", [sys.executable, "-c", BARE, node], None))
            for i in range(repeat):
                for label, cmd, extra in rotated(runs, i):
                    (bare if label == "bare" else again[label]).append(
                        timed(cmd, env_for(dom, extra)))
    for label, _, _ in variants:
        add(f"{label} repeated", again[label])
    add("bare rclpy (baseline)", bare)
    return medians


def ratios(m: dict[str, float]) -> None:
    def ratio(a: str, b: str) -> None:
        if a in m and b in m:
            print(f"  {a + ' / ' + b:<72} {m[a] / m[b]:5.2f}")

    fast = f"cli, node announcing every {ANNOUNCE_S:g} s"
    print("ratios of medians:")
    ratio("cli repeated", "bare rclpy (baseline)")
    ratio("cli first", "cli repeated")
    ratio("cli, Fast DDS defaults first", "cli first")
    ratio("cli, Fast DDS defaults repeated", "cli repeated")
    ratio(f"{fast} first", "cli first")
    ratio(f"{fast} repeated", "cli repeated")
    ratio("cli, --other first", "cli first")
    ratio("cli, --other repeated", "cli repeated")
    ratio("bare rclpy (baseline)", "python + import rclpy")
    floor = m["python + import rclpy"]
    print(f"  above the floor (python + import rclpy, {floor:.3f} s): cli repeated "
          f"{m['cli repeated'] - floor:.3f} s, bare rclpy "
          f"{m['bare rclpy (baseline)'] - floor:.3f} s, {fast} repeated "
          f"{m[f'{fast} repeated'] - floor:.3f} s")


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--target", choices=("stub", "controller"), default="stub")
    ap.add_argument("--other", metavar="PYTHONPATH", default=None,
                    help="also time the CLI of this PYTHONPATH (e.g. an older copy)")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="bench-paramcli-") as tmp:
        medians = measure(args.target, max(1, args.repeat), Path(tmp), args.other)
    ratios(medians)
    return 0


if __name__ == "__main__":
    sys.exit(main())
