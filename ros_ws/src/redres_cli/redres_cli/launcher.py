"""``redres launch``: run a scenario on the real ROS graph, record it, check it, summarize it.

Sequence (every wait is a wall-clock polling loop with short sleeps; nothing blocks):

1. resolve the scenario (:func:`redres_core.params.load_scenario`) and the model; check the
   bag target (:func:`redres_bag.headless.check_bag_target`): errors exit 2 before any
   process starts;
2. isolation: a free domain leased from :mod:`redres_cli.domains` (free by
   construction, no wait), or the user's ``ROS_DOMAIN_ID`` if set: then a pre-flight
   refuses it (exit 2, nothing started or written) if another redres launch holds its
   launch lock or the probe finds another graph there (redres nodes, or publishers on the
   contract's topics; up to 3.5 s, one discovery announcement period, when there is none);
   ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` for every child;
3. a run dir (temp) with the resolved params file (``use_sim_time`` true, plant
   ``autostart`` false), the recorder's files, node statistics and logs;
4. start the recorder, wait for its ready file; start ``redres_traj``,
   ``redres_controller``, ``redres_sim`` and tell the recorder their pids (it records only
   these nodes in these processes, counts the rest, and creates the bag at the plant's
   first ``/clock``); wait until the graph is complete (a small rclpy node checks every
   expected publisher/subscription of every node and of the recorder) plus a short
   grace, refuse (exit 2, no bag) if anything else publishes there; call
   ``/redres_sim/start``;
5. wait for: the plant's exit 0 (done) | any process dying (stop the rest, keep the bag,
   exit 1 naming it with the tail of its log) | the timeout (exit 1) | SIGINT/SIGTERM
   (stop everything cleanly, bag kept, its summary and verdict ``interrupted``, exit 130);
   with ``progress`` (stderr a terminal, no ``--json``) one self-overwriting line shows
   simulated time, steps/s and the ETA, from the plant's ``/diagnostics`` (~1 Hz, read by
   the launcher's probe; redrawn 2x/s);
6. SIGINT traj and controller, collect their statistics, write the expected counts for
   the recorder, SIGINT it, wait; verify that the bag holds exactly what every node says
   it published on every step topic (exit 1 naming the topic otherwise, bag kept);
7. read the bag back and summarize it like ``redres sim`` (:mod:`redres_analysis.bagmetrics`),
   with the run's verdict from the bag (:mod:`redres_analysis.bagverdict`: the plant's
   recorded facts); the exit code is the verdict's (:class:`redres_core.errors.ExitCode`).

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

from redres_cli.errors import RedresToolsError
from redres_core import topics as T
from redres_core.params import NODE_CONTROLLER, NODE_SIM, NODE_TRAJ, NODES, ParamValue

EXIT_OK, EXIT_FAIL, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130
RECORDER = "recorder"
GRAPH_TIMEOUT_S = 60.0
GRAPH_GRACE_S = 0.2
READY_TIMEOUT_S = 30.0
START_TIMEOUT_S = 10.0
STOP_GRACE_S = 5.0
RECORDER_STOP_S = 15.0
POLL_S = 0.02
#: pre-flight on a domain the user exported: with nothing found, the probe looks this long
#: [s]. Every Fast DDS participant announces itself at least every 3 s (its lease
#: announcement period; ours too after the 30 initial ones), so this sees every live one
#: on the host even if it did not answer the probe; most answer at once (0.2-1.7 s after
#: the probe's creation on this 2-core machine with two busy loops) ...
PREFLIGHT_S = 3.5
#: ... with something found: at least this long [s], to name all of it ...
PREFLIGHT_NAMING_S = 1.0
#: ... and until the graph it sees has not changed for this long, every publisher named [s]
PREFLIGHT_QUIET_S = 0.5
#: ... but never longer than this [s]
PREFLIGHT_MAX_S = 6.0
#: node names (and prefixes) that are redres's: such a node on the domain is another graph
REDRES_NODE_PREFIXES: tuple[str, ...] = (*NODES, "redres_recorder", "redres_launch_",
                                         "redres_play")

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
#: meet at the next periodic one (3 s; docs/notes/ros-transport.md). After those, a
#: participant announces itself every 0.5 s instead of 3 s, so a client that joins later
#: (``redres param``) sees a node within ~0.5 s (docs/notes/issue8-cli.md).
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
          <leaseAnnouncement><sec>0</sec><nanosec>500000000</nanosec></leaseAnnouncement>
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
    """The executable of node package ``name`` (exe = package name): where ``ros2 run``
    looks after ``colcon build`` (the ament index), else the venv, else PATH
    (:func:`redres_cli.installed.executable`)."""
    from redres_cli.installed import executable

    found = executable(name, name)
    if found is None:
        raise LaunchError(f"executable '{name}' not found (ament index, next to "
                          f"{sys.executable}, PATH); is the {name} package installed?",
                          EXIT_USAGE)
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

    def foreign_graph(self, members: Mapping[str, int] | None = None,
                      own_nodes: Sequence[str] = ()) -> tuple[list[str], bool]:
        """What the probe sees of another graph, and whether discovery is still under way.

        Another graph: a node with a redres name (:data:`REDRES_NODE_PREFIXES`) that is not
        one of ours, and any publisher on a contract topic but ``/parameter_events`` (every
        rclpy node has one) that is not one of ``members`` (node name -> pid: the launch's
        processes, by the pid in the endpoint's Fast DDS GUID, see
        :func:`redres_recorder.recorder.gid_pid16`). ``own_nodes``: further names of ours (the
        recorder). Each item reads ``/name`` or ``/name publishing /topic, ...``; under way:
        a publisher the graph has not named yet.
        """
        from redres_recorder.recorder import gid_pid16

        own = {self.node.get_name(), *own_nodes, *(members or {})}
        pid16 = {name: pid & 0xFFFF for name, pid in (members or {}).items()}
        seen: dict[str, int] = {}
        for name, ns in self.node.get_node_names_and_namespaces():
            full = name if ns in ("/", "") else f"{ns.rstrip('/')}/{name}"
            seen[full] = seen.get(full, 0) + 1
        found: dict[str, set[str]] = {}
        for full, n in seen.items():
            if full.startswith(REDRES_NODE_PREFIXES) and (full not in own or n > 1):
                found.setdefault(f"/{full}" + (f" (x{n})" if n > 1 else ""), set())
        under_way = False
        for topic in T.TOPIC_TYPES:
            if topic == T.PARAMETER_EVENTS:
                continue
            for info in self.node.get_publishers_info_by_topic(topic):
                name = info.node_name
                if not name or name.startswith("_NODE_NAME_UNKNOWN"):
                    if gid_pid16(bytes(info.endpoint_gid)) in pid16.values():
                        continue    # one of ours, not named in the graph yet
                    under_way = True
                    found.setdefault("an unnamed node", set()).add(topic)
                    continue
                if info.node_namespace not in ("/", ""):
                    name = f"{info.node_namespace.rstrip('/')}/{name}"
                if name in pid16 and gid_pid16(bytes(info.endpoint_gid)) == pid16[name]:
                    continue
                key = f"/{name}" + (f" (x{seen[name]})" if seen.get(name, 0) > 1 else "")
                found.setdefault(key, set()).add(topic)
        return [key + (f" publishing {', '.join(sorted(tops))}" if tops else "")
                for key, tops in sorted(found.items())], under_way

    def wait_foreign_graph(self, check: Callable[[], None]) -> list[str]:
        """Look for another graph on a domain where nothing of ours runs yet (pre-flight):
        what is found (:meth:`foreign_graph`, [] for nothing) once the view is settled (no
        change for :data:`PREFLIGHT_QUIET_S`, every publisher named) and
        :data:`PREFLIGHT_NAMING_S` (something found) or :data:`PREFLIGHT_S` (nothing) have
        passed; at most :data:`PREFLIGHT_MAX_S`.

        Found early, as a rule: the probe announces itself every 0.1 s and an existing Fast
        DDS participant answers a participant it discovers at once with its own data
        (``PDPListener``: ``assignRemoteEndpoints``); nothing found is only sure after one
        announcement period of the others (3 s), hence :data:`PREFLIGHT_S`.
        """
        t0 = time.monotonic()
        last: list[str] | None = None
        changed = t0
        while True:
            check()
            found, under_way = self.foreign_graph()
            now = time.monotonic()
            if found != last:
                last, changed = found, now
            settled = not under_way and now - changed >= PREFLIGHT_QUIET_S
            if settled and now - t0 >= (PREFLIGHT_NAMING_S if found else PREFLIGHT_S):
                return found
            if now - t0 >= PREFLIGHT_MAX_S:
                return found
            time.sleep(POLL_S)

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
    progress: bool = False


@dataclass
class LaunchResult:
    """Outcome of a launch that recorded a readable bag (done or interrupted).

    ``summary`` carries the verdict (``outcome``, ``outcome_reason``, mode, late/held
    steps, ...); ``exit_code`` is the verdict's (130 when interrupted).
    """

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
    exit_code: int = EXIT_OK
    interrupted: bool = False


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


def n_steps_of(params: Mapping[str, ParamValue]) -> int:
    """Plant steps of the scenario (:func:`redres_core.sim.n_steps`)."""
    from redres_core.sim import n_steps

    return n_steps(params)


class _Progress:
    """One self-overwriting progress line on a terminal: simulated time, steps/s, ETA.

    Fed by the plant's ``/diagnostics`` (its ``step`` value, ~1 Hz and on state changes)
    through the launcher's probe; redrawn every :attr:`PERIOD_S` (the ETA counts down in
    between). steps/s is the mean since the start call, so the ETA is steady.
    """

    PERIOD_S = 0.5

    def __init__(self, out: TextIO, dt: float, steps: int) -> None:
        self.out = out
        self.dt = dt
        self.steps = max(int(steps), 1)
        self.t_start: float | None = None
        self.step = 0
        self.t_step: float | None = None
        self.rate = math.nan
        self._next_draw = 0.0
        self._drawn = False
        self._sub: Any = None
        self.received = 0

    def subscribe(self, probe: GraphProbe) -> None:
        """Read the plant's statuses with the probe's node (volatile reader, live only)."""
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.qos import QoSProfile, ReliabilityPolicy

        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self._sub = probe.node.create_subscription(DiagnosticArray, T.DIAGNOSTICS,
                                                   self._on_diagnostics, qos)

    def started(self, now: float) -> None:
        self.t_start = now

    def _on_diagnostics(self, msg: Any) -> None:
        self.received += 1
        for status in msg.status:
            if status.name.lstrip("/") != NODE_SIM:
                continue
            values = {kv.key: kv.value for kv in status.values}
            try:
                step = int(values["step"])
            except (KeyError, ValueError):
                continue
            self.update(step, time.monotonic())

    def update(self, step: int, now: float) -> None:
        """The plant reported ``step`` at wall time ``now`` [s, monotonic]."""
        if step < self.step:
            return
        self.step, self.t_step = step, now
        if self.t_start is not None and now > self.t_start and step > 0:
            self.rate = step / (now - self.t_start)

    def line(self, now: float) -> str:
        """The progress text at wall time ``now``."""
        total = self.steps * self.dt
        text = f"t = {self.step * self.dt:.2f} / {total:.2f} s"
        if math.isfinite(self.rate) and self.rate > 0 and self.t_step is not None:
            eta = max((self.steps - self.step) / self.rate - (now - self.t_step), 0.0)
            text += f"  {self.rate:.0f} steps/s  ETA {eta:.0f} s"
        else:
            text += "  (waiting for the plant's first report)"
        return f"redres launch: {text}"

    def tick(self, probe: GraphProbe, now: float) -> None:
        """Every :attr:`PERIOD_S`: take the statuses that came (a few spins of the probe,
        nothing in between: its executor costs CPU the run needs) and redraw."""
        if now < self._next_draw:
            return
        for _ in range(16):
            before = self.received
            probe.executor.spin_once(timeout_sec=0.0)
            if self.received == before:        # nothing was waiting
                break
        self.draw(time.monotonic())

    def draw(self, now: float) -> None:
        if now < self._next_draw:
            return
        self._next_draw = now + self.PERIOD_S
        with contextlib.suppress(OSError, ValueError):
            self.out.write(f"\r{self.line(now)}\x1b[K")
            self.out.flush()
            self._drawn = True

    def clear(self) -> None:
        """Erase the line (before any other output)."""
        if self._drawn:
            with contextlib.suppress(OSError, ValueError):
                self.out.write("\r\x1b[K")
                self.out.flush()
            self._drawn = False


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
        self.run_t0: float | None = None      # wall time of the start call
        self.run_end: float | None = None     # ... and of the end of the run (or its stop)
        self.verdict: Any = None              # redres_core.verdict.Verdict of the bag

    def mark(self, phase: str) -> None:
        """Record the wall time [s] since the launch began at the end of ``phase``."""
        self.timings[phase] = round(time.monotonic() - self._t0, 3)

    def say(self, text: str) -> None:
        print(f"redres launch: {text}", file=self.err, flush=True)

    # -- preparation (no process started) ------------------------------------------------
    def prepare(self) -> None:
        from redres_bag import check_bag_target, default_bag_path
        from redres_cli.installed import resolve_scenario
        from redres_core.params import load_scenario
        from redres_core.sim import build

        self.scenario_path = resolve_scenario(self.opts.scenario)
        self.name = self.scenario_path.stem
        self.params = load_scenario(self.scenario_path, self.opts.overrides)
        build(self.params)  # model and sizes, before anything starts
        self.bag = Path(self.opts.out) if self.opts.out else default_bag_path(self.name)
        bag_parent_existed = self.bag.parent.exists()
        check_bag_target(self.bag)
        self.timeout = (self.opts.timeout if self.opts.timeout is not None
                        else default_timeout(self.params))
        if not (self.timeout > 0 and math.isfinite(self.timeout)):
            raise LaunchError(f"--timeout must be > 0 s, got {self.opts.timeout}", EXIT_USAGE)
        self.domain_id = self._pick_domain()
        if self.domain_exported:
            try:
                self._preflight()
            except BaseException:
                if not bag_parent_existed:   # leave no empty bags/ behind either
                    with contextlib.suppress(OSError):
                        self.bag.parent.rmdir()
                raise

    def _pick_domain(self) -> int:
        """The user's ROS_DOMAIN_ID (its launch lock claimed: another redres launch there is
        noted for :meth:`_preflight`) or a free domain leased with its launch lock."""
        from redres_cli.domains import DomainBusy, claim_for_launch, lease_free_domain

        given = os.environ.get("ROS_DOMAIN_ID", "").strip()
        self.domain_exported = bool(given)
        self.domain_busy: DomainBusy | None = None
        if given:
            try:
                domain = int(given)
            except ValueError:
                raise LaunchError(f"ROS_DOMAIN_ID={given!r} is not an integer",
                                  EXIT_USAGE) from None
            if not 0 <= domain <= 232:
                raise LaunchError(f"ROS_DOMAIN_ID={domain} is outside 0..232", EXIT_USAGE)
            try:
                self.lease = claim_for_launch(domain)
            except DomainBusy as err:
                self.domain_busy = err
            return domain
        self.lease = lease_free_domain(for_launch=True)
        return int(self.lease.domain_id)

    def _preflight(self) -> None:
        """On a domain the user exported: refuse (exit 2, before any process, bag or run
        file exists) if another graph is there: another redres launch holding the domain's
        launch lock, or what the probe finds (:meth:`GraphProbe.wait_foreign_graph`). The
        probe stays up for the launch. A leased domain is free by construction: no wait."""
        from redres_core.errors import ExitCode

        try:
            self._start_probe()
            assert self.probe is not None
            found = self.probe.wait_foreign_graph(lambda: None)
        except BaseException:
            self._release_preflight()
            raise
        busy = self.domain_busy
        if not found and busy is None:
            return
        self._release_preflight()
        what = "; ".join(found) if found else "no node seen yet"
        who = f"{busy} (nodes: {what})" if busy is not None else \
            f"another graph runs on ROS_DOMAIN_ID={self.domain_id}: {what}"
        raise LaunchError(f"{who}; refusing to launch into it, nothing started or "
                          f"recorded; unset ROS_DOMAIN_ID to let redres launch lease a free "
                          f"domain, or export an unused one", int(ExitCode.USAGE))

    def _release_preflight(self) -> None:
        if self.probe is not None:
            self.probe.close()
            self.probe = None
        if self.lease is not None:
            self.lease.release()
            self.lease = None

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
        pass_fds = tuple(self.lease.fds) if self.lease is not None else ()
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
        from redres_bag.headless import custom_data
        from redres_core.params import to_params_yaml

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
        self.members_file = self.run_dir / "launch.members.json"
        self.env = self._env()

    def _start_recorder(self) -> None:
        # SIGTERM if the launcher dies: the recorder then closes the bag cleanly
        self.recorder_node = f"redres_recorder_{os.getpid()}"
        self._spawn(RECORDER, [sys.executable, "-m", "redres_recorder.recorder",
                               "--out", str(self.bag.resolve()),
                               "--custom-data-file", str(self.custom_file),
                               "--ready-file", str(self.ready_file),
                               "--expected-file", str(self.expected_file),
                               "--counts-file", str(self.counts_file),
                               "--members-file", str(self.members_file),
                               "--start-on-clock",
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
        # the recorder keeps only these nodes in these processes (setpriv execs: same pid)
        _write_json_atomic(self.members_file, {"nodes": self.members()})

    def members(self) -> dict[str, int]:
        """The launch's nodes and their processes: node name -> pid."""
        return {name: self.procs[name].popen.pid for name in NODES if name in self.procs}

    def _start_probe(self) -> None:
        """The launcher's probe (once: the pre-flight's is kept). Before the run dir exists
        (pre-flight) its DDS profile is a temporary file, and this process's environment is
        restored afterwards (the run files and the children see the user's)."""
        if self.probe is not None:
            return
        if self.run_dir is not None:
            os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"  # this process's probe
            if self.dds_profile is not None:
                os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(self.dds_profile)
            self.probe = GraphProbe(self.domain_id)
            return
        saved = {k: os.environ.get(k) for k in ("ROS_AUTOMATIC_DISCOVERY_RANGE", *_PROFILE_VARS)}
        rmw = os.environ.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
        profile: Path | None = None
        try:
            os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
            if rmw.startswith("rmw_fastrtps") and not any(saved[v] for v in _PROFILE_VARS):
                fd, name = tempfile.mkstemp(prefix="redres-probe-", suffix=".xml")
                profile = Path(name)
                with os.fdopen(fd, "w", encoding="utf-8") as fh:
                    fh.write(DDS_PROFILE_XML)
                os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(profile)
            self.probe = GraphProbe(self.domain_id)
        finally:
            for key, value in saved.items():
                if value is None:
                    os.environ.pop(key, None)
                else:
                    os.environ[key] = value
            if profile is not None:
                with contextlib.suppress(OSError):
                    profile.unlink()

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
        self._refuse_foreign_graph()
        # a short grace for the last matches (transient-local readers would get anything
        # published before from the writers' history anyway)
        end = time.monotonic() + GRAPH_GRACE_S
        while time.monotonic() < end:
            self._check_alive()
            time.sleep(POLL_S)
        # last look before the start call (which would reach every plant on the domain)
        self._refuse_foreign_graph()

    def _refuse_foreign_graph(self) -> None:
        """Exit 2 (no bag: the recorder creates it at the first /clock) if nodes or
        publishers that are not this launch's are on the domain (what the pre-flight missed
        or what came since: a second publisher on a step topic, a node of our name)."""
        from redres_core.errors import ExitCode

        assert self.probe is not None
        found, _ = self.probe.foreign_graph(self.members(), own_nodes=(self.recorder_node,))
        if found:
            raise LaunchError(f"another graph runs on ROS_DOMAIN_ID={self.domain_id}: "
                              f"{'; '.join(found)}; refusing to start, nothing recorded; "
                              f"unset ROS_DOMAIN_ID to let redres launch lease a free domain, "
                              f"or export an unused one", int(ExitCode.USAGE))

    def _run(self) -> float:
        assert self.probe is not None
        progress = _Progress(self.err, float(self.params["dt"]),  # type: ignore[arg-type]
                             n_steps_of(self.params)) if self.opts.progress else None
        if progress is not None:
            progress.subscribe(self.probe)   # before the start: matched when steps flow
        t0 = time.monotonic()
        self.run_t0 = t0
        self.start_message = self.probe.start(START_TIMEOUT_S, self._check_alive)
        if progress is None:
            self.probe.close()  # idle from here on; keeps its CPU and traffic off the run
            self.probe = None
        else:
            progress.started(time.monotonic())
        deadline = t0 + self.timeout
        plant = self.procs[NODE_SIM]
        try:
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
                    raise LaunchError(f"timeout: the run did not finish within "
                                      f"{self.timeout:g} s of wall time (plant published "
                                      f"{stats.get('published', {}).get(T.CLOCK, '?')} "
                                      f"clock ticks so far; --timeout to wait longer)")
                if progress is not None and self.probe is not None:
                    progress.tick(self.probe, time.monotonic())
                time.sleep(POLL_S)
        finally:
            self.run_end = time.monotonic()
            if progress is not None:
                progress.clear()
                if self.probe is not None:
                    self.probe.close()
                    self.probe = None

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
        from redres_bag import is_complete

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
        """The bag's metrics and verdict (the one bag -> facts -> verdict path)."""
        from redres_analysis.bagmetrics import summarize_bag
        from redres_analysis.bagverdict import verdict_of_bag
        from redres_bag import read_bag

        data = read_bag(self.bag)
        summary = summarize_bag(data)
        self.verdict = verdict_of_bag(data)[1]      # the same facts summarize_bag judged
        summary["wall_s"] = wall
        summary["rtf"] = summary["t_end"] / wall if wall > 0 else math.inf
        summary["steps_per_s"] = summary["steps"] / wall if wall > 0 else math.inf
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
                                    self.warnings, dict(self.timings),
                                    exit_code=int(self.verdict.exit_code))
            except Interrupted:
                self._shutdown()
                if self.run_dir is not None:
                    self.say(f"logs kept in {self.run_dir}")
                where = self._bag_state()
                result = self._interrupted_result()
                if result is None:
                    raise LaunchError(f"interrupted; all nodes stopped, {where}",
                                      EXIT_INTERRUPTED) from None
                self.say(f"interrupted; all nodes stopped, {where}")
                return result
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

    def _interrupted_result(self) -> LaunchResult | None:
        """The summary of an interrupted run's bag (its verdict as the bag records it:
        ``interrupted`` when the plant reported the signal), or None without a readable
        bag with torques. Exit code 130 whatever the verdict: the user stopped it."""
        from redres_bag import BagError, is_complete

        if not (self.bag.exists() and is_complete(self.bag)):
            return None
        if self.run_t0 is None:
            wall = 0.0
        else:
            wall = (self.run_end if self.run_end is not None else time.monotonic()) - \
                self.run_t0
        try:
            summary = self._summarize(wall)
        except BagError:
            return None
        # run_dir None: "logs kept in" was said already
        return LaunchResult(self.params, self.name, self.bag, self.domain_id, summary,
                            self.stats, self.recorder_report or {}, None, wall,
                            self.warnings, dict(self.timings),
                            exit_code=EXIT_INTERRUPTED, interrupted=True)

    def _bag_state(self) -> str:
        from redres_bag import is_complete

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
