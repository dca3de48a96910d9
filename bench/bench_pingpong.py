#!/usr/bin/env python3
"""Transport benchmarks for the redres ROS graph (rclpy + Fast DDS, real processes).

Two measurements, each between separate OS processes started with ``subprocess``
(this file re-executes itself as the child, so it works when imported too):

``pingpong``
    ``sensor_msgs/JointState`` (3 joints, name/position/velocity/effort filled)
    ping -> echo -> pong, reliable + volatile QoS, KEEP_ALL or KEEP_LAST(depth).
    Optionally a third "recorder-like" process subscribes to both topics with
    ``raw=True`` (bytes only, no deserialisation), to show the cost of an extra
    subscriber. Result: round trips per second.

``lockstep``
    The redres lockstep (docs/design.md): plant publishes ``/clock`` then
    ``/joint_states`` for ``t_i``, controller answers ``/redres/torque`` stamped
    ``t_i``; optionally the trajectory node answers every ``/clock`` with the
    reference for ``t + dt`` (``/redres/reference``). The plant waits for the reply
    either inside executor callbacks (``callback``) or from a loop around
    ``executor.spin_once`` (``spin_once``). Optional ``use_sim_time`` on the
    controller/traj nodes, with a check of ``node.get_clock().now()`` against the
    stamp of the message being handled. Result: steps per second.

Library use (same-process baseline for another benchmark)::

    from bench_pingpong import pingpong_rate, pingpong, lockstep
    rate = pingpong_rate('events', 2000, 160)                  # round trips / s
    rate = pingpong_rate('events', 2000, 160, affinity='split')  # stabler figure
    res = lockstep('events', 2000, 161, wait='callback', traj=True)  # dict, res['rate']

CLI (about 6 min for ``--all --repeat 5`` on 2 cores)::

    python bench/bench_pingpong.py                     # pingpong matrix (+ CPU pinning rows)
    python bench/bench_pingpong.py --lockstep          # lockstep matrix
    python bench/bench_pingpong.py --all --repeat 5 --affinity split --json out.json

Every child gets ``ROS_DOMAIN_ID=<domain_id>`` (lockstep uses ``domain_id + 1``) and
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``; children are stopped with SIGTERM, then
SIGKILL, in a ``finally``. Each run is bounded by ``max_seconds`` of measurement plus
start-up (~0.5-3 s); a stalled run fails after ``max_seconds + 30`` s.

Pitfalls this file works around (details in docs/notes/ros-transport.md):

* ``EventsExecutor.spin()`` / ``spin_once()`` / ``spin_until_future_complete()`` without a
  timeout never run a callback with these wheels: always pass ``timeout_sec``.
* A message published right after ``get_subscription_count() >= 1`` between freshly
  started processes is sometimes lost (volatile durability): the ping and step 0 of
  the lockstep are re-sent until answered.
* Fast DDS may print errors on *stdout*: results are read from the last JSON line.
* Run-to-run spread is +-30 % with free scheduling on 2 cores; ``affinity='split'`` pins
  the processes to alternate CPUs and is both faster and stabler.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from typing import Any

PING_TOPIC = '/redres_bench/ping'
PONG_TOPIC = '/redres_bench/pong'
JOINTS = ['joint1', 'joint2', 'joint3']
EXECUTORS = ('events', 'single')

# --------------------------------------------------------------------------- parent side


def _child_env(domain_id: int) -> dict[str, str]:
    env = dict(os.environ)
    env['ROS_DOMAIN_ID'] = str(int(domain_id))
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['PYTHONUNBUFFERED'] = '1'
    return env


def _spawn(role: str, cfg: dict[str, Any], domain_id: int) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, os.path.abspath(__file__), '--child', role, json.dumps(cfg)],
        env=_child_env(domain_id), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        stdin=subprocess.DEVNULL, text=True)


def _stop(procs: list[subprocess.Popen], grace: float = 3.0) -> None:
    """SIGTERM (rclpy shuts the context down, the child prints its stats), then SIGKILL."""
    for p in procs:
        if p.poll() is None:
            p.terminate()
    deadline = time.monotonic() + grace
    for p in procs:
        try:
            p.wait(timeout=max(0.05, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def _last_json(text: str) -> dict[str, Any] | None:
    for line in reversed(text.splitlines()):
        line = line.strip()
        if line.startswith('{'):
            try:
                return json.loads(line)
            except ValueError:
                pass
    return None


AFFINITIES = ('free', 'same', 'split')


def _cpu_for(affinity: str, index: int) -> int | None:
    """'free': OS decides; 'same': every process on CPU 0; 'split': alternate CPUs 0/1."""
    if affinity == 'free':
        return None
    if affinity == 'same':
        return 0
    if affinity == 'split':
        return index % max(1, len(os.sched_getaffinity(0)))
    raise ValueError(f'affinity must be one of {AFFINITIES}, got {affinity!r}')


def _run_group(main_role: str, main_cfg: dict[str, Any],
               helpers: list[tuple], domain_id: int, timeout: float,
               affinity: str = 'free') -> dict[str, Any]:
    """Start helpers, then the main child; wait for main; stop helpers; gather JSON."""
    procs: list[subprocess.Popen] = []
    try:
        for k, (role, cfg) in enumerate(helpers):
            procs.append(_spawn(role, dict(cfg, cpu=_cpu_for(affinity, k + 1)), domain_id))
        main = _spawn(main_role, dict(main_cfg, cpu=_cpu_for(affinity, 0)), domain_id)
        procs.append(main)
        try:
            out, err = main.communicate(timeout=timeout)
        except subprocess.TimeoutExpired as exc:
            main.kill()
            out, err = main.communicate()
            raise RuntimeError(f'{main_role} timed out after {timeout} s; stderr:\n'
                               f'{err[-2000:]}') from exc
        res = _last_json(out)
        if res is None:
            raise RuntimeError(f'{main_role} gave no result (rc={main.returncode}); '
                               f'stderr:\n{err[-2000:]}')
        _stop(procs[:-1])
        res['helpers'] = {}
        for (role, _), p in zip(helpers, procs[:-1]):
            out_h, err_h = p.communicate()
            res['helpers'][role] = _last_json(out_h) or {'rc': p.returncode,
                                                         'stderr': err_h[-500:]}
        return res
    finally:
        _stop(procs, grace=1.0)


def pingpong(executor: str = 'events', n: int = 3000, domain_id: int = 160, *,
             history: str = 'keep_all', depth: int = 10, listener: bool = False,
             max_seconds: float = 3.0, warmup: int = 200,
             affinity: str = 'free') -> dict[str, Any]:
    """Run one ping-pong measurement; return the full result dict (rate, CPU, counts)."""
    if executor not in EXECUTORS:
        raise ValueError(f'executor must be one of {EXECUTORS}, got {executor!r}')
    if history not in ('keep_all', 'keep_last'):
        raise ValueError(f'history must be keep_all or keep_last, got {history!r}')
    subs = 2 if listener else 1
    cfg = dict(executor=executor, n=int(n), history=history, depth=int(depth),
               warmup=int(warmup), max_seconds=float(max_seconds), expect_subs=subs)
    helpers = [('echo', cfg)]
    if listener:
        helpers.append(('listener', cfg))
    return _run_group('ping', cfg, helpers, domain_id, timeout=max_seconds + 30.0,
                      affinity=affinity)


def pingpong_rate(executor: str, n: int, domain_id: int, *, history: str = 'keep_all',
                  depth: int = 10, listener: bool = False, max_seconds: float = 3.0,
                  warmup: int = 200, affinity: str = 'free') -> float:
    """Round trips per second of a JointState ping-pong between two processes.

    ``executor``: ``'events'`` (``rclpy.experimental.EventsExecutor``) or ``'single'``
    (``SingleThreadedExecutor``), used by both processes. ``n`` round trips are timed
    after ``warmup`` untimed ones; the run stops early after ``max_seconds``.
    ``listener=True`` adds a third process subscribing to both topics with ``raw=True``.
    ``affinity``: ``'free'`` (OS scheduling), ``'same'`` (all processes pinned to CPU 0),
    ``'split'`` (ping on CPU 0, echo on CPU 1, listener on CPU 0).
    Runs vary by +-30 % on a 2-core VM: take the median of several calls.
    """
    return float(pingpong(executor, n, domain_id, history=history, depth=depth,
                          listener=listener, max_seconds=max_seconds,
                          warmup=warmup, affinity=affinity)['rate'])


def lockstep(executor: str = 'events', n: int = 3000, domain_id: int = 161, *,
             wait: str = 'callback', traj: bool = True, use_sim_time: bool = False,
             max_seconds: float = 3.0, warmup: int = 200,
             affinity: str = 'free') -> dict[str, Any]:
    """Run the plant/controller(/traj) lockstep; return steps/s and sim-time checks."""
    if wait not in ('callback', 'spin_once'):
        raise ValueError(f'wait must be callback or spin_once, got {wait!r}')
    cfg = dict(executor=executor, n=int(n), warmup=int(warmup), max_seconds=float(max_seconds),
               wait=wait, traj=bool(traj), use_sim_time=bool(use_sim_time), dt_ns=1_000_000)
    helpers = [('controller', cfg)]
    if traj:
        helpers.append(('traj', cfg))
    return _run_group('plant', cfg, helpers, domain_id, timeout=max_seconds + 30.0,
                      affinity=affinity)


# --------------------------------------------------------------------------- child side


def _make_executor(name: str):
    if name == 'events':
        from rclpy.experimental import EventsExecutor
        return EventsExecutor()
    if name == 'single':
        from rclpy.executors import SingleThreadedExecutor
        return SingleThreadedExecutor()
    raise ValueError(name)


def _qos(cfg: dict[str, Any]):
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    if cfg.get('history', 'keep_all') == 'keep_all':
        return QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE)
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=int(cfg['depth']),
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


def _joint_state(seq: int):
    from sensor_msgs.msg import JointState
    m = JointState()
    m.header.stamp.sec = seq
    m.header.frame_id = ''
    m.name = list(JOINTS)
    m.position = [0.1, 0.2, 0.3]
    m.velocity = [0.0, 0.0, 0.0]
    m.effort = [0.0, 0.0, 0.0]
    return m


def _spin_until_shutdown(ex) -> None:
    # NOTE: with the rclpy 7.1.5/7.1.6 wheels, EventsExecutor.spin(), spin_once() and
    # spin_until_future_complete() *without a timeout* never run a callback (busy loop,
    # SIGTERM ignored). Always pass a finite timeout (float('inf') returns at once).
    import rclpy
    from rclpy.executors import ExternalShutdownException
    try:
        while rclpy.ok():
            ex.spin_once(timeout_sec=0.5)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass


def _wait_until(ex, cond, timeout: float = 20.0) -> None:
    deadline = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > deadline:
            raise RuntimeError('discovery/matching timed out')
        ex.spin_once(timeout_sec=0.005)


class _CpuWindow:
    """CPU seconds of this process between the first and the last ``mark``."""

    def __init__(self) -> None:
        self.c0 = self.c1 = None

    def mark(self) -> None:
        c = time.process_time()
        if self.c0 is None:
            self.c0 = c
        self.c1 = c

    def seconds(self) -> float:
        return 0.0 if self.c0 is None else self.c1 - self.c0


def _child_ping(cfg: dict[str, Any]) -> dict[str, Any]:
    import rclpy
    from rclpy.node import Node
    from rclpy.task import Future
    from sensor_msgs.msg import JointState

    rclpy.init()
    node = Node('bench_ping')
    qos = _qos(cfg)
    pub = node.create_publisher(JointState, PING_TOPIC, qos)
    warmup, n, max_s = cfg['warmup'], cfg['n'], cfg['max_seconds']
    st = dict(k=0, t0=None, t1=None, c0=None, c1=None, dup=0, resent=0, last=time.monotonic())
    done = Future()
    msg = _joint_state(0)

    def on_pong(m) -> None:
        if m.header.stamp.sec != st['k']:
            st['dup'] += 1
            return
        st['k'] += 1
        k = st['k']
        now = time.perf_counter()
        st['last'] = time.monotonic()
        if k == warmup:
            st['t0'], st['c0'] = now, time.process_time()
        if k > warmup and (k - warmup >= n or now - st['t0'] > max_s):
            st['t1'], st['c1'] = now, time.process_time()
            done.set_result(True)
            return
        msg.header.stamp.sec = k
        pub.publish(msg)

    node.create_subscription(JointState, PONG_TOPIC, on_pong, qos)

    def resend() -> None:  # guards against a lost first message; never fires when healthy
        if not done.done() and time.monotonic() - st['last'] > 1.0:
            st['resent'] += 1
            st['last'] = time.monotonic()
            msg.header.stamp.sec = st['k']
            pub.publish(msg)

    node.create_timer(0.25, resend)
    ex = _make_executor(cfg['executor'])
    ex.add_node(node)
    t_start = time.monotonic()
    _wait_until(ex, lambda: pub.get_subscription_count() >= cfg['expect_subs']
                and node.count_publishers(PONG_TOPIC) >= 1)
    match_s = time.monotonic() - t_start
    msg.header.stamp.sec = 0
    pub.publish(msg)
    ex.spin_until_future_complete(done, timeout_sec=max_s + 20.0)
    if not done.done():
        raise RuntimeError(f'ping-pong stalled at k={st["k"]}')
    timed = st['k'] - warmup
    wall = st['t1'] - st['t0']
    res = dict(executor=cfg['executor'], history=cfg['history'], depth=cfg['depth'],
               listener=cfg['expect_subs'] > 1, round_trips=timed, seconds=wall,
               rate=timed / wall, us_per_rt=1e6 * wall / timed,
               cpu_ping=(st['c1'] - st['c0']) / wall, dup=st['dup'], resent=st['resent'],
               match_s=match_s)
    ex.shutdown()
    node.destroy_node()
    rclpy.shutdown()
    return res


def _child_echo(cfg: dict[str, Any]) -> dict[str, Any]:
    import rclpy
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    rclpy.init()
    node = Node('bench_echo')
    qos = _qos(cfg)
    pub = node.create_publisher(JointState, PONG_TOPIC, qos)
    cpu = _CpuWindow()
    st = dict(count=0)
    warmup = cfg['warmup']

    def on_ping(m) -> None:
        st['count'] += 1
        if m.header.stamp.sec >= warmup:
            cpu.mark()
        pub.publish(m)  # republish the received message object

    node.create_subscription(JointState, PING_TOPIC, on_ping, qos)
    ex = _make_executor(cfg['executor'])
    ex.add_node(node)
    # Do not answer before our pong publisher is matched with everyone (ping, listener):
    # pings arriving meanwhile wait in the reader history.
    _wait_until(ex, lambda: pub.get_subscription_count() >= cfg['expect_subs'])
    _spin_until_shutdown(ex)
    return dict(count=st['count'], cpu_s=cpu.seconds())


def _child_listener(cfg: dict[str, Any]) -> dict[str, Any]:
    import rclpy
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    rclpy.init()
    node = Node('bench_listener')
    qos = _qos(cfg)
    cpu = _CpuWindow()
    st = dict(count=0, nbytes=0)

    def on_raw(data: bytes) -> None:  # what a recorder does: keep bytes, no deserialisation
        st['count'] += 1
        st['nbytes'] += len(data)
        cpu.mark()

    node.create_subscription(JointState, PING_TOPIC, on_raw, qos, raw=True)
    node.create_subscription(JointState, PONG_TOPIC, on_raw, qos, raw=True)
    ex = _make_executor(cfg['executor'])
    ex.add_node(node)
    _spin_until_shutdown(ex)
    return dict(count=st['count'], nbytes=st['nbytes'], cpu_s=cpu.seconds())


# ---- lockstep children

CLOCK_TOPIC = '/clock'
JS_TOPIC = '/joint_states'
TORQUE_TOPIC = '/redres/torque'
REF_TOPIC = '/redres/reference'


def _node(name: str, use_sim_time: bool):
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    over = [Parameter('use_sim_time', Parameter.Type.BOOL, True)] if use_sim_time else []
    return Node(name, parameter_overrides=over)


def _stamp_ns(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


class _SimTimeCheck:
    """Compare node.get_clock().now() with the stamp of the message being handled."""

    def __init__(self, node, enabled: bool) -> None:
        self.node, self.enabled = node, enabled
        self.equal = self.behind = self.ahead = 0
        self.max_lag_steps = 0

    def check(self, t_ns: int, dt_ns: int) -> None:
        if not self.enabled:
            return
        now = self.node.get_clock().now().nanoseconds
        if now == t_ns:
            self.equal += 1
        elif now < t_ns:
            self.behind += 1
            self.max_lag_steps = max(self.max_lag_steps, (t_ns - now) // dt_ns)
        else:
            self.ahead += 1

    def result(self) -> dict[str, Any]:
        return dict(clock_equal=self.equal, clock_behind=self.behind, clock_ahead=self.ahead,
                    clock_max_lag_steps=self.max_lag_steps,
                    ros_time_active=self.node.get_clock().ros_time_is_active)


def _child_plant(cfg: dict[str, Any]) -> dict[str, Any]:
    import rclpy
    from rclpy.task import Future
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState

    rclpy.init()
    node = _node('redres_sim', False)
    qos = _qos({'history': 'keep_all'})
    pub_clock = node.create_publisher(Clock, CLOCK_TOPIC, qos)
    pub_js = node.create_publisher(JointState, JS_TOPIC, qos)
    dt_ns, warmup, n, max_s = cfg['dt_ns'], cfg['warmup'], cfg['n'], cfg['max_seconds']
    dt = dt_ns * 1e-9
    st = dict(i=0, q=[0.1, 0.2, 0.3], v=[0.0, 0.0, 0.0], tau=[0.0, 0.0, 0.0],
              t0=None, t1=None, c0=None, c1=None, stale=0, reply=None)
    done = Future()
    clock_msg = Clock()
    js = JointState()
    js.name = list(JOINTS)

    def publish_state() -> None:
        t_ns = st['i'] * dt_ns
        clock_msg.clock.sec, clock_msg.clock.nanosec = divmod(t_ns, 1_000_000_000)
        pub_clock.publish(clock_msg)
        js.header.stamp = clock_msg.clock
        js.position, js.velocity, js.effort = st['q'], st['v'], st['tau']
        pub_js.publish(js)

    def integrate(tau) -> None:  # stand-in for the dynamics: semi-implicit Euler, unit mass
        st['v'] = [vi + dt * ti for vi, ti in zip(st['v'], tau)]
        st['q'] = [qi + dt * vi for qi, vi in zip(st['q'], st['v'])]
        st['tau'] = list(tau)
        st['i'] += 1

    def bookkeeping() -> bool:
        i, now = st['i'], time.perf_counter()
        if i == warmup:
            st['t0'], st['c0'] = now, time.process_time()
        if i > warmup and (i - warmup >= n or now - st['t0'] > max_s):
            st['t1'], st['c1'] = now, time.process_time()
            return True
        return False

    if cfg['wait'] == 'callback':
        def on_torque(m) -> None:
            if _stamp_ns(m.header.stamp) != st['i'] * dt_ns:
                st['stale'] += 1
                return
            integrate(m.effort)
            if bookkeeping():
                done.set_result(True)
                return
            publish_state()
    else:
        def on_torque(m) -> None:
            st['reply'] = m

    node.create_subscription(JointState, TORQUE_TOPIC, on_torque, qos)
    st['resent'] = 0
    st['t_pub0'] = time.monotonic()

    def resend_first() -> None:
        # "matched" on the publisher side does not guarantee the remote reader already
        # accepts our data (see docs/notes/ros-transport.md): repeat step 0 until answered.
        if st['i'] == 0 and time.monotonic() - st['t_pub0'] > 0.2:
            st['resent'] += 1
            st['t_pub0'] = time.monotonic()
            publish_state()

    if cfg['wait'] == 'callback':
        node.create_timer(0.1, resend_first)
    ex = _make_executor(cfg['executor'])
    ex.add_node(node)
    n_clock_subs = (1 if cfg['traj'] else 0) + (
        (2 if cfg['traj'] else 1) if cfg['use_sim_time'] else 0)
    t_start = time.monotonic()
    _wait_until(ex, lambda: pub_js.get_subscription_count() >= 1
                and pub_clock.get_subscription_count() >= n_clock_subs
                and node.count_publishers(TORQUE_TOPIC) >= 1)
    match_s = time.monotonic() - t_start
    st['t_pub0'] = time.monotonic()
    if cfg['wait'] == 'callback':
        publish_state()
        ex.spin_until_future_complete(done, timeout_sec=max_s + 20.0)
        if not done.done():
            raise RuntimeError(f'lockstep stalled at step {st["i"]}')
    else:
        deadline = time.monotonic() + max_s + 20.0
        while True:
            publish_state()
            while True:
                ex.spin_once(timeout_sec=0.1)
                resend_first()
                m = st['reply']
                if m is not None:
                    st['reply'] = None
                    if _stamp_ns(m.header.stamp) == st['i'] * dt_ns:
                        break
                    st['stale'] += 1
                if time.monotonic() > deadline:
                    raise RuntimeError(f'lockstep stalled at step {st["i"]}')
            integrate(m.effort)
            if bookkeeping():
                break
    steps = st['i'] - warmup
    wall = st['t1'] - st['t0']
    res = dict(executor=cfg['executor'], wait=cfg['wait'], traj=cfg['traj'],
               use_sim_time=cfg['use_sim_time'], steps=steps, seconds=wall,
               rate=steps / wall, us_per_step=1e6 * wall / steps,
               cpu_plant=(st['c1'] - st['c0']) / wall, stale=st['stale'], match_s=match_s,
               resent_first=st['resent'])
    ex.shutdown()
    node.destroy_node()
    rclpy.shutdown()
    return res


def _child_controller(cfg: dict[str, Any]) -> dict[str, Any]:
    import rclpy
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory

    rclpy.init()
    node = _node('redres_controller', cfg['use_sim_time'])
    qos = _qos({'history': 'keep_all'})
    pub = node.create_publisher(JointState, TORQUE_TOPIC, qos)
    dt_ns = cfg['dt_ns']
    simcheck = _SimTimeCheck(node, cfg['use_sim_time'])
    cpu = _CpuWindow()
    refs: dict[int, Any] = {}
    pending: dict[int, Any] = {}
    st = dict(count=0, waited_for_ref=0, n_js=0, n_ref=0)
    out = JointState()
    out.name = list(JOINTS)

    def answer(m, ref) -> None:
        q, v = m.position, m.velocity
        rx = ref.points[0].positions[0] if ref is not None else 0.0
        out.header.stamp = m.header.stamp
        out.position, out.velocity = q, v
        out.effort = [-10.0 * (qi - rx) - 2.0 * vi for qi, vi in zip(q, v)]
        pub.publish(out)
        st['count'] += 1
        if m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec >= cfg['warmup'] * dt_ns:
            cpu.mark()

    def on_js(m) -> None:
        st['n_js'] += 1
        t_ns = _stamp_ns(m.header.stamp)
        simcheck.check(t_ns, dt_ns)
        if not cfg['traj']:
            answer(m, None)
        elif t_ns in refs:
            answer(m, refs.pop(t_ns))
        else:  # reference not there yet: answer when it arrives
            st['waited_for_ref'] += 1
            pending[t_ns] = m

    def on_ref(r) -> None:
        st['n_ref'] += 1
        t_ns = _stamp_ns(r.header.stamp)
        if t_ns in pending:
            answer(pending.pop(t_ns), r)
        else:
            refs[t_ns] = r

    node.create_subscription(JointState, JS_TOPIC, on_js, qos)
    if cfg['traj']:
        node.create_subscription(JointTrajectory, REF_TOPIC, on_ref, qos)
    ex = _make_executor(cfg['executor'])
    ex.add_node(node)
    _wait_until(ex, lambda: pub.get_subscription_count() >= 1)
    _spin_until_shutdown(ex)
    res = dict(count=st['count'], waited_for_ref=st['waited_for_ref'], n_js=st['n_js'],
               n_ref=st['n_ref'], cpu_s=cpu.seconds())
    res.update(simcheck.result())
    return res


def _child_traj(cfg: dict[str, Any]) -> dict[str, Any]:
    import rclpy
    from builtin_interfaces.msg import Duration
    from rosgraph_msgs.msg import Clock
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    rclpy.init()
    node = _node('redres_traj', cfg['use_sim_time'])
    qos = _qos({'history': 'keep_all'})
    pub = node.create_publisher(JointTrajectory, REF_TOPIC, qos)
    dt_ns = cfg['dt_ns']
    simcheck = _SimTimeCheck(node, cfg['use_sim_time'])
    cpu = _CpuWindow()
    st = dict(count=0)

    def publish_ref(t_ns: int) -> None:
        r = JointTrajectory()
        r.header.stamp.sec, r.header.stamp.nanosec = divmod(t_ns, 1_000_000_000)
        r.joint_names = ['x', 'y']
        p = JointTrajectoryPoint()
        p.positions = [0.5, 0.1]
        p.velocities = [0.0, 0.0]
        p.accelerations = [0.0, 0.0]
        p.effort = [t_ns * 1e-9, 1.0]
        p.time_from_start = Duration(sec=r.header.stamp.sec, nanosec=r.header.stamp.nanosec)
        r.points = [p]
        pub.publish(r)

    def on_clock(c) -> None:
        t_ns = _stamp_ns(c.clock)
        simcheck.check(t_ns, dt_ns)
        if t_ns == 0:
            publish_ref(0)
        publish_ref(t_ns + dt_ns)
        st['count'] += 1
        if t_ns >= cfg['warmup'] * dt_ns:
            cpu.mark()

    node.create_subscription(Clock, CLOCK_TOPIC, on_clock, qos)
    ex = _make_executor(cfg['executor'])
    ex.add_node(node)
    _wait_until(ex, lambda: pub.get_subscription_count() >= 1)
    _spin_until_shutdown(ex)
    res = dict(count=st['count'], cpu_s=cpu.seconds())
    res.update(simcheck.result())
    return res


_CHILDREN = dict(ping=_child_ping, echo=_child_echo, listener=_child_listener,
                 plant=_child_plant, controller=_child_controller, traj=_child_traj)


def _child_main(role: str, cfg_json: str) -> int:
    cfg = json.loads(cfg_json)
    if cfg.get('cpu') is not None:  # before rclpy starts its threads: they inherit it
        os.sched_setaffinity(0, {int(cfg['cpu'])})
    res = _CHILDREN[role](cfg)
    print(json.dumps(res), flush=True)
    return 0


# --------------------------------------------------------------------------- CLI


def _median_run(fn, repeat: int, **kw) -> dict[str, Any]:
    runs = [fn(**kw) for _ in range(repeat)]
    best = dict(sorted(runs, key=lambda r: r['rate'])[len(runs) // 2])
    best['rates'] = [r['rate'] for r in runs]
    return best


def _fmt_rates(r: dict[str, Any]) -> str:
    rs = sorted(r['rates'])
    s = f"{statistics.median(rs):6.0f}/s"
    if len(rs) > 1:
        s += f" [{rs[0]:.0f}-{rs[-1]:.0f}]"
    return s


def _pp_row(args, ex: str, h: str, lst: bool, aff: str) -> dict[str, Any]:
    r = _median_run(pingpong, args.repeat, executor=ex, n=args.n, domain_id=args.domain_id,
                    history=h, depth=10, listener=lst, max_seconds=args.max_seconds,
                    affinity=aff)
    hs = 'KEEP_ALL' if h == 'keep_all' else 'KEEP_LAST10'
    cpu_e = r['helpers']['echo'].get('cpu_s', 0.0) / r['seconds']
    cpu = f"{r['cpu_ping']:.2f}/{cpu_e:.2f}"
    extra = ''
    if lst:
        lh = r['helpers'].get('listener', {})
        cpu += f"/{lh.get('cpu_s', 0.0) / r['seconds']:.2f}"
        extra = f"listener got {lh.get('count')} msgs"
    if r['resent'] or r['dup']:
        extra += f" re-sent {r['resent']} dup {r['dup']}"
    print(f"{ex:8} {hs:12} {'yes' if lst else 'no':8} {aff:6} {_fmt_rates(r):>20} "
          f"{1e6 / statistics.median(r['rates']):7.0f} {cpu:>16}  {extra}", flush=True)
    return r


def _print_pingpong(args) -> list[dict[str, Any]]:
    print(f'\nJointState ping-pong between processes (+1 raw listener), reliable/volatile, '
          f'n={args.n}, cap {args.max_seconds:.1f} s; median [min-max] of {args.repeat} runs')
    print(f"{'executor':8} {'history':12} {'listener':8} {'cpus':6} {'round trips':>20} "
          f"{'us/RT':>7} {'CPU (cores)':>16}  (CPU: ping/echo[/listener] during the run)")
    rows = [_pp_row(args, ex, h, lst, args.affinity)
            for ex in EXECUTORS for h in ('keep_all', 'keep_last') for lst in (False, True)]
    if args.affinity == 'free':
        for ex in EXECUTORS:
            for aff in ('same', 'split'):
                rows.append(_pp_row(args, ex, 'keep_all', False, aff))
    return rows


def _ls_row(args, ex: str, wait: str, traj: bool, ust: bool, aff: str) -> dict[str, Any]:
    r = _median_run(lockstep, args.repeat, executor=ex, n=args.n,
                    domain_id=args.domain_id + 1, wait=wait, traj=traj,
                    use_sim_time=ust, max_seconds=args.max_seconds, affinity=aff)
    c = r['helpers']['controller']
    t = r['helpers'].get('traj', {})
    cpu = f"{r['cpu_plant']:.2f}/{c.get('cpu_s', 0) / r['seconds']:.2f}"
    if traj:
        cpu += f"/{t.get('cpu_s', 0) / r['seconds']:.2f}"
    chk = ''
    if ust:
        def one(h):
            return (f"now==stamp {h.get('clock_equal')}, behind {h.get('clock_behind')}, "
                    f"ahead {h.get('clock_ahead')}")
        chk = 'ctl ' + one(c) + (' | traj ' + one(t) if traj else '')
    if r['resent_first'] or r['stale']:
        chk += f" step0 re-sent {r['resent_first']}x"
    print(f"{ex:8} {wait:10} {'yes' if traj else 'no':5} {'yes' if ust else 'no':8} {aff:6} "
          f"{_fmt_rates(r):>20} {1e6 / statistics.median(r['rates']):8.0f} {cpu:>15}  {chk}",
          flush=True)
    return r


def _print_lockstep(args) -> list[dict[str, Any]]:
    print(f'\nLockstep plant -> controller (-> traj), reliable KEEP_ALL, n={args.n}, '
          f'cap {args.max_seconds:.1f} s; median [min-max] of {args.repeat} runs')
    print(f"{'executor':8} {'plant wait':10} {'traj':5} {'sim_time':8} {'cpus':6} "
          f"{'steps':>20} {'us/step':>8} {'CPU (cores)':>15}  "
          f"(CPU: plant/ctl[/traj]; sim-time: ctl/traj clock vs message stamp)")
    configs = [
        ('events', 'callback', True, False),
        ('events', 'spin_once', True, False),
        ('single', 'callback', True, False),
        ('single', 'spin_once', True, False),
        ('events', 'callback', False, False),
        ('events', 'spin_once', False, False),
        ('events', 'callback', True, True),
        ('events', 'callback', False, True),
        ('single', 'callback', True, True),
    ]
    rows = [_ls_row(args, ex, wait, traj, ust, args.affinity)
            for ex, wait, traj, ust in configs]
    if args.affinity == 'free':
        for aff in ('same', 'split'):
            rows.append(_ls_row(args, 'events', 'callback', True, False, aff))
    return rows


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ['--child']:
        return _child_main(argv[1], argv[2])
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--lockstep', action='store_true', help='run the lockstep matrix only')
    ap.add_argument('--all', action='store_true', help='run pingpong and lockstep')
    ap.add_argument('-n', type=int, default=3000, help='timed round trips / steps per run')
    ap.add_argument('--max-seconds', type=float, default=3.0, help='cap per run')
    ap.add_argument('--repeat', type=int, default=3, help='runs per configuration (median)')
    ap.add_argument('--affinity', choices=AFFINITIES, default='free',
                    help="CPU pinning of the processes (default free, plus a same/split "
                         "comparison)")
    ap.add_argument('--domain-id', type=int, default=160, help='ROS_DOMAIN_ID (uses id, id+1)')
    ap.add_argument('--json', help='write all results to this file')
    args = ap.parse_args(argv)
    out: dict[str, Any] = {}
    if not args.lockstep or args.all:
        out['pingpong'] = _print_pingpong(args)
    if args.lockstep or args.all:
        out['lockstep'] = _print_lockstep(args)
    if args.json:
        with open(args.json, 'w') as f:
            json.dump(out, f, indent=1)
    return 0


if __name__ == '__main__':
    sys.exit(main())
