"""``redres launch``: run a scenario on the real ROS graph, record it, check it, summarize it.

Sequence (every wait is a wall-clock polling loop with short sleeps; nothing blocks):

1. resolve the scenario (:func:`redres_core.params.load_scenario`) and the model; check the
   bag target (:func:`redres_tools.runbag.check_bag_target`): errors exit 2 before any
   process starts;
2. isolation: the user's ``ROS_DOMAIN_ID`` if set, else a free one leased from
   :mod:`redres_tools.domains`; ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` for every child;
3. a run dir (temp) with the resolved params file (``use_sim_time`` true, plant
   ``autostart`` false), the recorder's files, node statistics and logs;
4. start the recorder, wait for its ready file; start ``redres_traj``,
   ``redres_controller``, ``redres_sim``; wait until the graph is complete (a small rclpy
   node checks every expected publisher/subscription of every node and of the recorder)
   plus a short grace; call ``/redres_sim/start``;
5. wait for: the plant's exit 0 (done) | any process dying (stop the rest, keep the bag,
   exit 1 naming it with the tail of its log) | the timeout (exit 1) | SIGINT/SIGTERM
   (stop everything cleanly, bag kept, exit 130);
6. SIGINT traj and controller, collect their statistics, write the expected counts for
   the recorder, SIGINT it, wait; verify that the bag holds exactly what every node says
   it published on every step topic (exit 1 naming the topic otherwise, bag kept);
7. read the bag back and summarize it like ``redres sim`` (:mod:`redres_tools.bagmetrics`).

Children run in their own sessions (a terminal's Ctrl-C reaches only the launcher, which
stops them in order) and, where util-linux ``setpriv`` exists, with a parent-death signal
(SIGKILL for the nodes, SIGTERM for the recorder, which then closes the bag), so they do
not outlive a launcher that is killed; they also inherit the domain lease, which thus
lasts as long as any of them.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

from redres_core import topics as T
from redres_core.params import NODE_CONTROLLER, NODE_SIM, NODE_TRAJ, NODES, ParamValue

from redres_tools.errors import RedresToolsError

EXIT_OK, EXIT_FAIL, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130
RECORDER = "recorder"
GRAPH_TIMEOUT_S = 60.0
GRAPH_GRACE_S = 0.2
READY_TIMEOUT_S = 30.0
START_TIMEOUT_S = 10.0
STOP_GRACE_S = 5.0
RECORDER_STOP_S = 15.0
POLL_S = 0.02

#: topic -> node publishing it (the step topics of docs/design.md).
PUBLISHER_OF: dict[str, str] = {
    T.CLOCK: NODE_SIM,
    T.JOINT_STATES: NODE_SIM,
    T.REFERENCE: NODE_TRAJ,
    T.TORQUE: NODE_CONTROLLER,
    T.CONTROLLER_STATE: NODE_CONTROLLER,
}
#: topic -> nodes that must subscribe to it before the run starts (the recorder: all).
SUBSCRIBERS_OF: dict[str, tuple[str, ...]] = {
    T.CLOCK: (NODE_TRAJ,),
    T.JOINT_STATES: (NODE_CONTROLLER,),
    T.REFERENCE: (NODE_CONTROLLER,),
    T.TORQUE: (NODE_SIM,),
}
START_SERVICE = f"/{NODE_SIM}/start"

#: Fast DDS profile for the launch's participants (unless the user has one): 30 initial
#: participant announcements 100 ms apart instead of Fast DDS's 5. Processes that start
#: at the same moment miss each other's first announcements and, with the default, only
#: meet at the next periodic one (3 s); measured here: graph complete ~1.2 s instead of
#: ~3.6 s after the nodes start.
#: Writers send a heartbeat every 100 ms instead of every 3 s: a reliable reader acks (and
#: a transient-local reader that matched late gets the writer's history) within ~0.1 s,
#: so a node's last messages before it exits (its final /diagnostics) are confirmed
#: delivered (``wait_for_all_acked`` in redres_ros.common.run_node) before it goes.
DDS_PROFILE_XML = """<?xml version="1.0" encoding="UTF-8" ?>
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="redres_launch" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <initialAnnouncements>
            <count>30</count>
            <period><nanosec>100000000</nanosec></period>
          </initialAnnouncements>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
  <data_writer profile_name="redres_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod><sec>0</sec><nanosec>100000000</nanosec></heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
"""
_PROFILE_VARS = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")


class LaunchError(RedresToolsError):
    """The launch failed; ``exit_code`` is the process exit code."""

    def __init__(self, message: str, exit_code: int = EXIT_FAIL) -> None:
        super().__init__(message)
        self.exit_code = exit_code


class Interrupted(Exception):
    """SIGINT/SIGTERM reached the launcher."""


# --------------------------------------------------------------------------------------
# processes
# --------------------------------------------------------------------------------------
_SETPRIV = shutil.which("setpriv")


def _pdeathsig_prefix(sig: str) -> list[str]:
    """``setpriv --pdeathsig SIG --`` (util-linux) if available: the child gets ``sig``
    when the launcher dies, even by SIGKILL. No ``preexec_fn`` (unsafe with the threads of
    the launcher's own rclpy participant)."""
    return [_SETPRIV, "--pdeathsig", sig, "--"] if _SETPRIV else []


@dataclass
class Proc:
    """One child process of the launch and its log file."""

    name: str
    popen: subprocess.Popen[bytes]
    log: Path
    stopped_by_us: bool = False

    def poll(self) -> int | None:
        return self.popen.poll()

    def send(self, sig: int) -> None:
        if self.popen.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                self.popen.send_signal(sig)

    def wait(self, timeout: float) -> int | None:
        """Wait up to ``timeout`` s (polling); the exit code or None."""
        deadline = time.monotonic() + timeout
        while True:
            rc = self.popen.poll()
            if rc is not None or time.monotonic() >= deadline:
                return rc
            time.sleep(POLL_S)

    def stop(self, grace: float = STOP_GRACE_S, sig: int | None = signal.SIGINT) -> int:
        """Send ``sig`` (once; None: none, it was sent already), wait ``grace`` s, then
        SIGKILL; return the exit code. Never a second SIGINT: the nodes and the recorder
        take a second signal as "stop at once" (no statistics, no drain)."""
        self.stopped_by_us = True
        if sig is not None:
            self.send(sig)
        rc = self.wait(grace)
        if rc is None:
            with contextlib.suppress(ProcessLookupError):
                self.popen.kill()
            rc = self.popen.wait()
        return rc

    def tail(self, lines: int = 25) -> str:
        try:
            text = self.log.read_text(encoding="utf-8", errors="replace")
        except OSError:
            return "(no log)"
        return "\n".join(text.rstrip("\n").splitlines()[-lines:])


def describe_exit(rc: int | None) -> str:
    """``exit code 3`` / ``killed by SIGKILL`` / ``running``."""
    if rc is None:
        return "running"
    if rc < 0:
        try:
            return f"killed by {signal.Signals(-rc).name}"
        except ValueError:
            return f"killed by signal {-rc}"
    return f"exit code {rc}"


def node_executable(name: str) -> str:
    """The node executable next to this Python (the venv), else on PATH."""
    local = Path(sys.executable).parent / name
    if local.exists():
        return str(local)
    found = shutil.which(name)
    if found is None:
        raise LaunchError(f"executable '{name}' not found (next to {sys.executable} or on "
                          f"PATH); is the {name} package installed?", EXIT_USAGE)
    return found


# --------------------------------------------------------------------------------------
# graph checks (launcher's own rclpy node)
# --------------------------------------------------------------------------------------
class GraphProbe:
    """A small rclpy node on the launch's domain: endpoint checks and the start call."""

    def __init__(self, domain_id: int) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from rclpy.signals import SignalHandlerOptions
        from std_srvs.srv import Trigger

        self._rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(args=[], context=self.context, domain_id=domain_id,
                   signal_handler_options=SignalHandlerOptions.NO)
        try:
            self.node = Node(f"redres_launch_{os.getpid()}", context=self.context,
                             start_parameter_services=False, enable_rosout=False)
            self.executor = SingleThreadedExecutor(context=self.context)
            self.executor.add_node(self.node)
            self.start_client = self.node.create_client(Trigger, START_SERVICE)
        except BaseException:
            self.close()
            raise

    def missing(self, recorder_node: str) -> list[str]:
        """Endpoints not (yet) in the graph, as readable strings."""
        missing: list[str] = []
        for topic in T.TOPIC_TYPES:
            subs = {info.node_name for info in
                    self.node.get_subscriptions_info_by_topic(topic)
                    if info.node_namespace in ("/", "")}
            pubs = {info.node_name for info in
                    self.node.get_publishers_info_by_topic(topic)
                    if info.node_namespace in ("/", "")}
            if topic in PUBLISHER_OF and PUBLISHER_OF[topic] not in pubs:
                missing.append(f"{PUBLISHER_OF[topic]} publishing {topic}")
            for node in SUBSCRIBERS_OF.get(topic, ()):
                if node not in subs:
                    missing.append(f"{node} subscribed to {topic}")
            if recorder_node not in subs:
                missing.append(f"the recorder subscribed to {topic}")
        if not self.start_client.service_is_ready():
            missing.append(f"service {START_SERVICE}")
        return missing

    def duplicates(self) -> list[str]:
        """Step topics with more than one publisher (another graph on this domain?)."""
        dup = []
        for topic in PUBLISHER_OF:
            pubs = self.node.get_publishers_info_by_topic(topic)
            if len(pubs) > 1:
                dup.append(f"{topic} ({len(pubs)} publishers)")
        return dup

    def start(self, timeout: float, check: Callable[[], None]) -> str:
        """Call /redres_sim/start; return its message. ``check`` runs while waiting."""
        from std_srvs.srv import Trigger

        future = self.start_client.call_async(Trigger.Request())
        deadline = time.monotonic() + timeout
        while not future.done():
            check()
            if time.monotonic() >= deadline:
                raise LaunchError(f"{NODE_SIM} did not answer {START_SERVICE} within "
                                  f"{timeout:g} s")
            self.executor.spin_once(timeout_sec=POLL_S)
        if future.exception() is not None:
            raise LaunchError(f"{START_SERVICE} failed: {future.exception()}")
        response = future.result()
        if not response.success:
            raise LaunchError(f"{NODE_SIM} refused to start: {response.message}")
        return str(response.message)

    def close(self) -> None:
        with contextlib.suppress(Exception):
            if getattr(self, "executor", None) is not None:
                self.executor.shutdown()
        with contextlib.suppress(Exception):
            if getattr(self, "node", None) is not None:
                self.node.destroy_node()
        with contextlib.suppress(Exception):
            self._rclpy.shutdown(context=self.context)


# --------------------------------------------------------------------------------------
# the launch
# --------------------------------------------------------------------------------------
@dataclass
class LaunchOptions:
    """What ``redres launch`` was asked to do."""

    scenario: Path
    overrides: Sequence[str] = ()
    out: Path | None = None
    timeout: float | None = None
    keep_logs: bool = False
    graph_timeout: float = GRAPH_TIMEOUT_S


@dataclass
class LaunchResult:
    """Outcome of a successful launch."""

    params: dict[str, ParamValue]
    scenario: str
    bag: Path
    domain_id: int
    summary: dict[str, Any]
    stats: dict[str, dict[str, Any]]
    recorder: dict[str, Any]
    run_dir: Path | None
    wall_s: float
    warnings: list[str] = field(default_factory=list)
    timings: dict[str, float] = field(default_factory=dict)


def default_timeout(params: Mapping[str, ParamValue]) -> float:
    """30 s + 20 x (duration + settle) of wall time."""
    total = float(params["duration"]) + float(params["settle"])  # type: ignore[arg-type]
    return 30.0 + 20.0 * total


def _read_json(path: Path) -> dict[str, Any] | None:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def _write_json_atomic(path: Path, obj: Any) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(obj), encoding="utf-8")
    os.replace(tmp, path)


class _SignalFlag:
    """SIGINT/SIGTERM -> a flag (restored on exit)."""

    def __init__(self) -> None:
        self.received: int | None = None
        self._old: dict[int, Any] = {}

    def __enter__(self) -> _SignalFlag:
        for sig in (signal.SIGINT, signal.SIGTERM):
            self._old[sig] = signal.signal(sig, self._handle)
        return self

    def _handle(self, signum: int, _frame: Any) -> None:
        self.received = signum

    def __exit__(self, *exc: object) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)

    def check(self) -> None:
        if self.received is not None:
            raise Interrupted()


class Launch:
    """One ``redres launch`` run (see the module docstring). Use :meth:`run`."""

    def __init__(self, opts: LaunchOptions, *, err: TextIO | None = None) -> None:
        self.opts = opts
        self.err = err or sys.stderr
        self.procs: dict[str, Proc] = {}
        self.lease: Any = None
        self.run_dir: Path | None = None
        self.probe: GraphProbe | None = None
        self.signals = _SignalFlag()
        self.stats: dict[str, dict[str, Any]] = {}
        self.recorder_report: dict[str, Any] | None = None
        self.warnings: list[str] = []
        self.timings: dict[str, float] = {}
        self._t0 = time.monotonic()

    def mark(self, phase: str) -> None:
        """Record the wall time [s] since the launch began at the end of ``phase``."""
        self.timings[phase] = round(time.monotonic() - self._t0, 3)

    def say(self, text: str) -> None:
        print(f"redres launch: {text}", file=self.err, flush=True)

    # -- preparation (no process started) ------------------------------------------------
    def prepare(self) -> None:
        from redres_core.params import load_scenario
        from redres_core.sim import build

        from redres_tools.runbag import check_bag_target, default_bag_path

        self.scenario_path = Path(self.opts.scenario)
        self.name = self.scenario_path.stem
        self.params = load_scenario(self.scenario_path, self.opts.overrides)
        build(self.params)  # model and sizes, before anything starts
        self.bag = Path(self.opts.out) if self.opts.out else default_bag_path(self.name)
        check_bag_target(self.bag)
        self.timeout = (self.opts.timeout if self.opts.timeout is not None
                        else default_timeout(self.params))
        if not (self.timeout > 0 and math.isfinite(self.timeout)):
            raise LaunchError(f"--timeout must be > 0 s, got {self.opts.timeout}", EXIT_USAGE)
        self.domain_id = self._pick_domain()

    def _pick_domain(self) -> int:
        from redres_tools.domains import lease_free_domain

        given = os.environ.get("ROS_DOMAIN_ID", "").strip()
        if given:
            try:
                domain = int(given)
            except ValueError:
                raise LaunchError(f"ROS_DOMAIN_ID={given!r} is not an integer",
                                  EXIT_USAGE) from None
            if not 0 <= domain <= 232:
                raise LaunchError(f"ROS_DOMAIN_ID={domain} is outside 0..232", EXIT_USAGE)
            return domain
        self.lease = lease_free_domain()
        return int(self.lease.domain_id)

    # -- processes ----------------------------------------------------------------------
    def _env(self) -> dict[str, str]:
        env = dict(os.environ)
        env["ROS_DOMAIN_ID"] = str(self.domain_id)
        env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        env["REDRES_STATS_DIR"] = str(self.stats_dir)
        env["PYTHONUNBUFFERED"] = "1"
        env.setdefault("RCUTILS_COLORIZED_OUTPUT", "0")
        if self.dds_profile is not None:
            env["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(self.dds_profile)
        return env

    def _spawn(self, name: str, cmd: Sequence[str], deathsig: str = "KILL") -> Proc:
        log = self.log_dir / f"{name}.log"
        pass_fds = (self.lease.fd,) if self.lease is not None and self.lease.fd >= 0 else ()
        with open(log, "wb") as fh:
            popen = subprocess.Popen(_pdeathsig_prefix(deathsig) + list(cmd), env=self.env,
                                     stdout=fh, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL, cwd=str(self.run_dir),
                                     start_new_session=True, pass_fds=pass_fds)
        proc = Proc(name, popen, log)
        self.procs[name] = proc
        return proc

    def _check_alive(self, names: Sequence[str] | None = None) -> None:
        """Interrupt -> Interrupted; a dead child -> LaunchError with its log tail."""
        self.signals.check()
        for name in names or list(self.procs):
            proc = self.procs[name]
            rc = proc.poll()
            if rc is not None and not proc.stopped_by_us:
                raise self._died(proc, rc)

    def _died(self, proc: Proc, rc: int) -> LaunchError:
        label = "the recorder" if proc.name == RECORDER else proc.name
        self._print_tail(proc)
        code = EXIT_USAGE if rc == 2 and proc.name != RECORDER else EXIT_FAIL
        return LaunchError(f"{label} died ({describe_exit(rc)}); log: {proc.log}", code)

    def _print_tail(self, proc: Proc) -> None:
        print(f"--- last lines of {proc.log.name} ---\n{proc.tail()}\n---", file=self.err,
              flush=True)

    # -- phases -------------------------------------------------------------------------
    def _write_run_files(self) -> None:
        from redres_core.params import to_params_yaml

        from redres_tools.runbag import custom_data

        self.run_dir = Path(tempfile.mkdtemp(prefix=f"redres-launch-{self.name}-"))
        self.log_dir = self.run_dir / "logs"
        self.stats_dir = self.run_dir / "stats"
        self.log_dir.mkdir()
        self.stats_dir.mkdir()
        self.params_file = self.run_dir / "params.yaml"
        node_params = dict(self.params)
        node_params["autostart"] = False
        self.params_file.write_text(to_params_yaml(
            node_params, use_sim_time=True,
            header=f"# redres launch {self.scenario_path} (resolved)\n"), encoding="utf-8")
        self.custom_file = self.run_dir / "custom_data.json"
        self.custom_file.write_text(json.dumps(custom_data(self.params, self.name, "launch")),
                                    encoding="utf-8")
        self.dds_profile: Path | None = None
        rmw = os.environ.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
        if rmw.startswith("rmw_fastrtps") and not any(os.environ.get(v) for v in _PROFILE_VARS):
            self.dds_profile = self.run_dir / "fastdds_profile.xml"
            self.dds_profile.write_text(DDS_PROFILE_XML, encoding="utf-8")
        self.ready_file = self.run_dir / "recorder.ready"
        self.expected_file = self.run_dir / "recorder.expected.json"
        self.counts_file = self.run_dir / "recorder.counts.json"
        self.env = self._env()

    def _start_recorder(self) -> None:
        # SIGTERM if the launcher dies: the recorder then closes the bag cleanly
        self.recorder_node = f"redres_recorder_{os.getpid()}"
        self._spawn(RECORDER, [sys.executable, "-m", "redres_tools.recorder",
                               "--out", str(self.bag.resolve()),
                               "--custom-data-file", str(self.custom_file),
                               "--ready-file", str(self.ready_file),
                               "--expected-file", str(self.expected_file),
                               "--counts-file", str(self.counts_file),
                               "--node-name", self.recorder_node], deathsig="TERM")

    def _wait_recorder_ready(self) -> None:
        deadline = time.monotonic() + READY_TIMEOUT_S
        while not self.ready_file.exists():
            self._check_alive([RECORDER])
            if time.monotonic() >= deadline:
                self._print_tail(self.procs[RECORDER])
                raise LaunchError(f"the recorder was not ready within {READY_TIMEOUT_S:g} s")
            time.sleep(POLL_S)

    def _start_nodes(self) -> None:
        exes = {name: node_executable(name) for name in NODES}
        for name in (NODE_TRAJ, NODE_CONTROLLER, NODE_SIM):
            self._spawn(name, [exes[name], "--ros-args", "--params-file",
                               str(self.params_file)])

    def _start_probe(self) -> None:
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"  # this process's probe
        if self.dds_profile is not None:
            os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(self.dds_profile)
        self.probe = GraphProbe(self.domain_id)

    def _wait_graph(self) -> None:
        assert self.probe is not None
        deadline = time.monotonic() + self.opts.graph_timeout
        while True:
            self._check_alive()
            missing = self.probe.missing(self.recorder_node)
            if not missing:
                break
            if time.monotonic() >= deadline:
                raise LaunchError(f"the graph was not complete after "
                                  f"{self.opts.graph_timeout:g} s; missing: "
                                  f"{'; '.join(missing)}")
            time.sleep(0.05)
        dup = self.probe.duplicates()
        if dup:
            raise LaunchError(f"another redres graph seems to run on ROS_DOMAIN_ID="
                              f"{self.domain_id}: {', '.join(dup)}; unset ROS_DOMAIN_ID to "
                              f"let redres launch pick a free one")
        # a short grace for the last matches (transient-local readers would get anything
        # published before from the writers' history anyway)
        end = time.monotonic() + GRAPH_GRACE_S
        while time.monotonic() < end:
            self._check_alive()
            time.sleep(POLL_S)

    def _run(self) -> float:
        assert self.probe is not None
        t0 = time.monotonic()
        self.start_message = self.probe.start(START_TIMEOUT_S, self._check_alive)
        self.probe.close()  # idle from here on; keeps its CPU and traffic off the run
        self.probe = None
        deadline = t0 + self.timeout
        plant = self.procs[NODE_SIM]
        while True:
            self.signals.check()
            rc = plant.poll()
            if rc is not None:
                wall = time.monotonic() - t0
                if rc != 0:
                    raise self._died(plant, rc)
                return wall
            self._check_alive([n for n in self.procs if n != NODE_SIM])
            if time.monotonic() >= deadline:
                stats = _read_json(self.stats_dir / f"{NODE_SIM}.json") or {}
                raise LaunchError(f"timeout: the run did not finish within {self.timeout:g} "
                                  f"s of wall time (plant published "
                                  f"{stats.get('published', {}).get(T.CLOCK, '?')} clock "
                                  f"ticks so far; --timeout to wait longer)")
            time.sleep(POLL_S)

    def _collect_stats(self) -> None:
        for name in NODES:
            data = _read_json(self.stats_dir / f"{name}.json")
            if data is not None:
                self.stats[name] = data

    def _expected_counts(self) -> dict[str, int]:
        expected: dict[str, int] = {}
        for topic, node in PUBLISHER_OF.items():
            published = self.stats.get(node, {}).get("published")
            if isinstance(published, dict):
                expected[topic] = int(published.get(topic, 0))
        # /diagnostics: every node publishes it; the sum over the nodes that wrote stats
        diag = [self.stats.get(node, {}).get("published") for node in NODES]
        if any(isinstance(p, dict) for p in diag):
            expected[T.DIAGNOSTICS] = sum(int(p.get(T.DIAGNOSTICS, 0)) for p in diag
                                          if isinstance(p, dict))
        return expected

    def _stop_nodes(self, names: Sequence[str]) -> None:
        for name in names:
            proc = self.procs.get(name)
            if proc is not None and proc.poll() is None:
                proc.stopped_by_us = True
                proc.send(signal.SIGINT)
        for name in names:
            proc = self.procs.get(name)
            if proc is not None:
                rc = proc.stop(STOP_GRACE_S, sig=None)
                if rc not in (0, None) and rc != -signal.SIGINT:
                    self.warnings.append(f"{name} stopped with {describe_exit(rc)}")

    def _stop_recorder(self) -> dict[str, Any] | None:
        proc = self.procs.get(RECORDER)
        if proc is None:
            return None
        self._collect_stats()
        expected = self._expected_counts()
        with contextlib.suppress(OSError):
            _write_json_atomic(self.expected_file, expected)
        rc = proc.stop(RECORDER_STOP_S)
        report = _read_json(self.counts_file)
        if rc != 0:
            self.warnings.append(f"the recorder stopped with {describe_exit(rc)}")
            self._print_tail(proc)
        self.recorder_report = report
        return report

    def _verify(self) -> None:
        from redres_tools.bagio import is_complete

        report = self.recorder_report
        if report is None:
            raise LaunchError(f"the recorder gave no counts; bag {self.bag} may be "
                              f"incomplete (redres bag repair {self.bag})")
        if report.get("error"):
            raise LaunchError(f"the recorder failed: {report['error']}; bag {self.bag}")
        if not is_complete(self.bag):
            raise LaunchError(f"bag {self.bag} is not complete (redres bag repair {self.bag})")
        counts = report.get("counts", {})
        expected = self._expected_counts()
        bad = []
        for topic, node in PUBLISHER_OF.items():
            if topic not in expected:
                bad.append(f"{topic}: no statistics from {node}")
            elif int(counts.get(topic, 0)) != expected[topic]:
                bad.append(f"{topic}: {node} published {expected[topic]}, bag has "
                           f"{counts.get(topic, 0)}")
        if all(node in self.stats for node in NODES) and \
                int(counts.get(T.DIAGNOSTICS, 0)) != expected.get(T.DIAGNOSTICS, 0):
            bad.append(f"{T.DIAGNOSTICS}: the nodes published "
                       f"{expected.get(T.DIAGNOSTICS, 0)}, bag has "
                       f"{counts.get(T.DIAGNOSTICS, 0)}")
        run = self.stats.get(NODE_SIM, {}).get("run", {})
        # one message per step and topic: lockstep only (in realtime the controller may
        # skip a state, e.g. the first ones before any reference)
        if run.get("complete") and not run.get("diverged") and \
                self.params.get("mode", "lockstep") == "lockstep":
            want = int(run.get("steps", -1)) + 1
            for topic in PUBLISHER_OF:
                if topic in expected and expected[topic] != want:
                    bad.append(f"{topic}: {PUBLISHER_OF[topic]} published {expected[topic]} "
                               f"messages for a run of {want - 1} steps (want {want})")
        if bad:
            raise LaunchError("recorded counts do not match: " + "; ".join(bad)
                              + f" (bag kept: {self.bag})")
        for name, st in self.stats.items():
            dropped = {k: v for k, v in (st.get("dropped") or {}).items() if v}
            if dropped:
                self.warnings.append(f"{name} dropped messages: {dropped}")

    def _summarize(self, wall: float) -> dict[str, Any]:
        from redres_tools.bagio import read_bag
        from redres_tools.bagmetrics import summarize_bag

        run = self.stats.get(NODE_SIM, {}).get("run", {})
        data = read_bag(self.bag)
        summary = summarize_bag(data, diverged=bool(run.get("diverged", False)))
        summary["wall_s"] = wall
        summary["rtf"] = summary["t_end"] / wall if wall > 0 else math.inf
        summary["steps_per_s"] = summary["steps"] / wall if wall > 0 else math.inf
        reason = str(run.get("reason", ""))
        if reason.startswith("diverged: "):
            reason = reason[len("diverged: "):]  # as redres sim words it
        summary["diverged_reason"] = reason if run.get("diverged") else ""
        summary["scenario"] = self.name
        summary["bag"] = str(self.bag)
        summary["domain_id"] = self.domain_id
        return summary

    # -- everything -------------------------------------------------------------------------
    def run(self) -> LaunchResult:
        """Do the launch; raise :class:`LaunchError` (exit code attached) on failure."""
        self.prepare()
        ok = False
        with self.signals:
            try:
                self._write_run_files()
                hint_env = "" if os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE") == \
                    "LOCALHOST" else "ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST "
                self.say(f"{self.name} on ROS_DOMAIN_ID={self.domain_id}; retune live with: "
                         f"{hint_env}ROS_DOMAIN_ID={self.domain_id} redres param set "
                         f"/redres_controller k 1.0")
                # the probe first, so that its discovery overlaps the nodes' start-up; the
                # recorder first of the processes; nothing flows before the start call
                self._start_probe()
                self._start_recorder()
                self._start_nodes()
                self._wait_recorder_ready()
                self.mark("recorder_ready")
                self._wait_graph()
                self.mark("graph_complete")
                wall = self._run()
                self.mark("run_done")
                self._stop_nodes([NODE_TRAJ, NODE_CONTROLLER])
                self.mark("nodes_stopped")
                self._stop_recorder()
                self.mark("recorder_stopped")
                self._verify()
                summary = self._summarize(wall)
                self.mark("summarized")
                ok = True
                return LaunchResult(self.params, self.name, self.bag, self.domain_id,
                                    summary, self.stats, self.recorder_report or {},
                                    self.run_dir if self.opts.keep_logs else None, wall,
                                    self.warnings, dict(self.timings))
            except Interrupted:
                self._shutdown()
                if self.run_dir is not None:
                    self.say(f"logs kept in {self.run_dir}")
                where = self._bag_state()
                raise LaunchError(f"interrupted; all nodes stopped, {where}",
                                  EXIT_INTERRUPTED) from None
            except BaseException as err:
                self._shutdown()
                if self.run_dir is not None:
                    self.say(f"logs kept in {self.run_dir}")
                if isinstance(err, LaunchError) and getattr(self, "bag", None) is not None \
                        and self.procs:
                    self.say(self._bag_state())   # kept / incomplete: repair hint
                raise
            finally:
                self._cleanup(keep=self.opts.keep_logs or not ok)

    def _bag_state(self) -> str:
        from redres_tools.bagio import is_complete

        if self.bag.exists() and is_complete(self.bag):
            counts = (self.recorder_report or {}).get("counts", {})
            return f"bag {self.bag} kept ({counts.get(T.CLOCK, '?')} steps recorded)"
        if self.bag.exists():
            return f"bag {self.bag} is incomplete (redres bag repair {self.bag})"
        return "no bag recorded"

    def _shutdown(self) -> None:
        """Stop everything in order (plant first), the recorder last with the counts."""
        if self.probe is not None:
            self.probe.close()
            self.probe = None
        self._stop_nodes([n for n in (NODE_SIM, NODE_TRAJ, NODE_CONTROLLER)
                          if n in self.procs])
        if RECORDER in self.procs and self.procs[RECORDER].poll() is None:
            self._stop_recorder()

    def _cleanup(self, keep: bool) -> None:
        for proc in self.procs.values():
            if proc.poll() is None:
                proc.stop(1.0, signal.SIGKILL)
        if self.lease is not None:
            self.lease.release()
        if self.run_dir is not None and not keep:
            shutil.rmtree(self.run_dir, ignore_errors=True)


def launch(opts: LaunchOptions, *, err: TextIO | None = None) -> LaunchResult:
    """Run one launch (see :class:`Launch`)."""
    return Launch(opts, err=err).run()
