"""The redres recorder: every topic of the contract into a bag, as raw CDR bytes, from the
launch's own publishers only.

Run as a process (the launcher does)::

    python -m redres_recorder.recorder --out BAG --custom-data-file F.json \\
        [--ready-file P] [--expected-file E] [--counts-file C] \\
        [--members-file M] [--start-on-clock]

or use :class:`Recorder` in-process (call :meth:`Recorder.spin_once`; never hand its node
to an executor).

Taking messages. One rclpy node subscribes with ``raw=True`` to every topic of
:data:`RECORDED_TYPES` (the contract, :data:`redres_core.topics.TOPIC_TYPES`, plus
``/rosout``). No executor runs its subscriptions: the recorder waits on them with an rcl
wait set (one wake-up per burst, :data:`TAKE_BATCH_S`) and takes each message with
``rcl_take_serialized_message`` (librcl through ctypes, :class:`RawTaker`), which yields
the CDR bytes *and* the message's ``rmw_message_info_t`` with the publisher's GID. (rclpy's
own MessageInfo, a subscription callback's optional second argument, has no GID in rclpy
7.1: only timestamps and sequence numbers; and the EventsExecutor fails on such callbacks
with a SystemError.) The bytes go to :meth:`redres_bag.BagWriter.write_raw`;
nothing is deserialized on the hot path. QoS: the contract's reliable / KEEP_ALL /
transient-local (a reader that matches a writer late still gets its history; a *volatile*
publisher does not match it), and rclpy's parameter-events QoS for ``/parameter_events``.

Whose messages. With a members file (``--members-file``: JSON ``{"nodes": {node name:
pid}}``, written by the launcher once it has started the nodes), a message is recorded only
if its publisher is one of the launch's nodes *in* one of the launch's processes:

* the process: in a Fast DDS GUID, prefix bytes 4-5 are the low 16 bits of the writing
  process's pid, little endian (Fast DDS ``GuidUtils``: bytes 0-1 vendor ``01 0f``, 2-3
  host id, 6-7 random per process); they must be a member's (and bytes 2-3 the
  recorder's own host id);
* the node: the graph's name of that endpoint GID (``Node.get_publishers_info_by_topic``)
  must be that member's name.

A hand-started ``redres_traj`` has the right name in another process; another launch's
nodes live in other processes. A publisher that the graph has not named yet is held back (in
memory, in order) until it is, at most :data:`PENDING_MAX_S` (then its process decides).
Messages from anybody else are dropped and counted (``foreign`` in the report), except
parameter *declarations*: every rclpy node, ``redres param`` and a refused launch's probe
included, announces its parameters once at start-up; they carry nothing of a run. The
count is kept in the bag's ``custom_data`` as :data:`redres_core.topics.META_FOREIGN`
(``metadata.yaml`` and an MCAP metadata record ``redres``; updated when it changes and at
close), so that the run's verdict says ``foreign_data``. Without a members file every
publisher is accepted and no count is written (``redres record``,
:mod:`redres_recorder.byhand`, records a graph started by hand this way).

``--start-on-clock``: the bag is created at the first ``/clock`` of an accepted publisher;
until then accepted messages (the nodes' start-up ``/diagnostics``) are held in memory. A
launch whose plant never starts (refused, failed or interrupted before its start call)
leaves no bag.

Log time of a message = its own stamp (docs/design.md: simulated time), read from the CDR
bytes: every recorded type starts with a ``builtin_interfaces/Time`` (``header.stamp``,
``Clock.clock``, ``ParameterEvent.stamp``), i.e. int32 sec + uint32 nanosec right after
the 4-byte encapsulation header. The bag of a lockstep run is therefore independent of
wall-clock timing. Two exceptions keep it so:

* a message stamped in wall-clock time (a node without ``use_sim_time``: stamp above
  :data:`WALL_CLOCK_NS`, far beyond any simulated time the schema allows) is logged at
  the latest ``/clock`` time seen instead;
* ``/parameter_events`` that only *declare* parameters (no changed or deleted ones: node
  start-up, or any rclpy tool that starts a node, e.g. ``redres param``) are not recorded
  (``--all-parameter-events`` keeps those of accepted publishers). Runtime changes are.

Stopping: on SIGINT/SIGTERM, if the expected-counts file (JSON ``{topic: count}``, written
by the launcher once the publishers have stopped) exists, keep taking until every count
is reached or :data:`EXPECTED_WAIT_S` pass, else drain :data:`DRAIN_S`; then close the bag
(complete and readable), print one JSON line ``{"counts": ..., ...}`` on stdout and write
the same object to ``--counts-file``. A second signal skips the wait. The bag is closed on
every exception too, and flushed every :data:`FLUSH_PERIOD_S` and by the writer's own
time/size budget, so a SIGKILL loses at most the last chunk (``redres bag repair``).

Exit codes: 0 stopped cleanly, 1 a write failed (bag closed with what it has), 2 bad
arguments (bag exists, unreadable custom data or members file).
"""

from __future__ import annotations

import argparse
import ctypes
import importlib
import json
import math
import os
import signal
import struct
import sys
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import redres_bag as bagio
from redres_core import topics as T

#: the nodes' log messages (rcl's rosout publisher; stamped in wall-clock time, so logged at
#: the latest ``/clock``). Not a step topic: no per-step count applies to it.
ROSOUT = "/rosout"
#: topic -> ROS type of everything recorded by default: the contract plus ``/rosout``.
RECORDED_TYPES: dict[str, str] = {**T.TOPIC_TYPES, ROSOUT: "rcl_interfaces/msg/Log"}
#: stamps at or above this [ns] (~11.6 days) are wall-clock time, not simulated time.
WALL_CLOCK_NS = 10**15
EXPECTED_WAIT_S = 3.0
DRAIN_S = 0.3
FLUSH_PERIOD_S = 0.5
NODE_NAME = "redres_recorder"
#: longest a publisher of a launch process is held back waiting for the graph to name its
#: node [s]; then the process alone decides.
PENDING_MAX_S = 5.0
#: how often held-back publishers are looked up again [s].
RETRY_PERIOD_S = 0.05
#: after a wake-up, let this much more arrive before taking [s]: a lockstep step's five
#: messages then cost one wake-up instead of five (the recorder is not in the loop).
TAKE_BATCH_S = 0.002
#: RTPS vendor id of eProsima Fast DDS (the first two bytes of its GUIDs).
FASTDDS_VENDOR = b"\x01\x0f"

_LE = struct.Struct("<iI")
_BE = struct.Struct(">iI")


def stamp_ns(data: bytes | memoryview) -> int:
    """The leading ``builtin_interfaces/Time`` of CDR ``data`` [ns].

    Raises:
        ValueError: not CDR (bad encapsulation header) or too short.
    """
    if len(data) < 12 or data[0] != 0 or data[1] not in (0, 1):
        raise ValueError("not a CDR message with a leading stamp")
    sec, nsec = (_LE if data[1] == 1 else _BE).unpack_from(data, 4)
    return sec * 1_000_000_000 + nsec


def message_class(msgtype: str) -> type:
    """The rclpy message class of ``pkg/msg/Name``."""
    pkg, kind, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{pkg}.{kind}"), name)


def gid_pid16(gid: bytes) -> int | None:
    """Low 16 bits of the pid of the process owning a Fast DDS endpoint ``gid`` (GUID prefix
    bytes 4-5, little endian); None if the GID is not Fast DDS's."""
    if len(gid) < 12 or gid[:2] != FASTDDS_VENDOR:
        return None
    return gid[4] | (gid[5] << 8)


def read_members(path: Path) -> dict[str, int] | None:
    """The launch's nodes ``{node name: pid}`` of a members file; None while it is missing.

    Raises:
        ValueError: the file is not ``{"nodes": {name: pid, ...}}``.
    """
    try:
        text = Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        return None
    except OSError as err:
        raise ValueError(f"members file {path}: {err.strerror}") from err
    try:
        nodes = json.loads(text)["nodes"]
        members = {str(name).lstrip("/"): int(pid) for name, pid in nodes.items()}
    except (ValueError, KeyError, TypeError, AttributeError) as err:
        raise ValueError(f"members file {path}: not {{\"nodes\": {{name: pid}}}}: "
                         f"{err}") from err
    return members


def _write_json_atomic(path: Path, obj: Any) -> None:
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    tmp.write_text(json.dumps(obj), encoding="utf-8")
    os.replace(tmp, path)


# --------------------------------------------------------------------------------------
# rcl_take_serialized_message through ctypes (rmw/types.h, rcutils/types/uint8_array.h of
# the installed Jazzy: RMW_GID_STORAGE_SIZE 16)
# --------------------------------------------------------------------------------------
class _Allocator(ctypes.Structure):
    _fields_ = [("allocate", ctypes.c_void_p), ("deallocate", ctypes.c_void_p),
                ("reallocate", ctypes.c_void_p), ("zero_allocate", ctypes.c_void_p),
                ("state", ctypes.c_void_p)]


class _Uint8Array(ctypes.Structure):
    _fields_ = [("buffer", ctypes.POINTER(ctypes.c_uint8)), ("buffer_length", ctypes.c_size_t),
                ("buffer_capacity", ctypes.c_size_t), ("allocator", _Allocator)]


class _Gid(ctypes.Structure):
    _fields_ = [("implementation_identifier", ctypes.c_char_p),
                ("data", ctypes.c_uint8 * 16)]


class _MessageInfo(ctypes.Structure):
    _fields_ = [("source_timestamp", ctypes.c_int64), ("received_timestamp", ctypes.c_int64),
                ("publication_sequence_number", ctypes.c_uint64),
                ("reception_sequence_number", ctypes.c_uint64),
                ("publisher_gid", _Gid), ("from_intra_process", ctypes.c_bool)]


class _ErrorString(ctypes.Structure):
    _fields_ = [("str", ctypes.c_char * 1024)]


_RCL_RET_OK = 0
_RCL_RET_SUBSCRIPTION_TAKE_FAILED = 401


def _loaded_library(name: str) -> ctypes.CDLL:
    """``name`` as already loaded into this process by rclpy (same copy, same state), else
    as the dynamic loader finds it."""
    import rclpy.impl.implementation_singleton  # noqa: F401  (loads librcl, librcutils)

    try:
        maps = Path("/proc/self/maps").read_text(encoding="utf-8", errors="replace")
    except OSError:
        maps = ""
    for line in maps.splitlines():
        path = line.split()[-1] if line.count(" ") >= 5 else ""
        if os.path.basename(path) == name:
            return ctypes.CDLL(path)
    return ctypes.CDLL(name)


class RawTaker:
    """Takes serialized messages and their publisher GIDs from rcl subscriptions.

    One reusable serialized-message buffer (grown by the rmw as needed) and one message-info
    struct; :meth:`take` copies the bytes out.
    """

    def __init__(self) -> None:
        rcl = _loaded_library("librcl.so")
        rcutils = _loaded_library("librcutils.so")
        self._take = rcl.rcl_take_serialized_message
        self._take.argtypes = [ctypes.c_void_p, ctypes.POINTER(_Uint8Array),
                               ctypes.POINTER(_MessageInfo), ctypes.c_void_p]
        self._take.restype = ctypes.c_int
        rcutils.rcutils_get_default_allocator.restype = _Allocator
        rcutils.rcutils_get_default_allocator.argtypes = []
        rcutils.rcutils_uint8_array_init.argtypes = [ctypes.POINTER(_Uint8Array),
                                                     ctypes.c_size_t,
                                                     ctypes.POINTER(_Allocator)]
        rcutils.rcutils_uint8_array_init.restype = ctypes.c_int
        rcutils.rcutils_uint8_array_fini.argtypes = [ctypes.POINTER(_Uint8Array)]
        rcutils.rcutils_uint8_array_fini.restype = ctypes.c_int
        rcutils.rcutils_get_error_string.argtypes = []
        rcutils.rcutils_get_error_string.restype = _ErrorString
        rcutils.rcutils_reset_error.argtypes = []
        rcutils.rcutils_reset_error.restype = None
        self._rcutils = rcutils
        self._allocator = rcutils.rcutils_get_default_allocator()
        self._buf = _Uint8Array()
        if rcutils.rcutils_uint8_array_init(ctypes.byref(self._buf), 4096,
                                            ctypes.byref(self._allocator)) != 0:
            raise RuntimeError(f"cannot allocate a serialized message: {self._error()}")
        self._ready = True
        self._info = _MessageInfo()
        self._buf_ref = ctypes.byref(self._buf)
        self._info_ref = ctypes.byref(self._info)
        self._gid_addr = (ctypes.addressof(self._info) + _MessageInfo.publisher_gid.offset
                          + _Gid.data.offset)

    def _error(self) -> str:
        text = self._rcutils.rcutils_get_error_string().str.decode(errors="replace")
        self._rcutils.rcutils_reset_error()
        return text

    def take(self, subscription_pointer: int) -> tuple[bytes, bytes] | None:
        """The next message of the rcl subscription at ``subscription_pointer`` as
        (CDR bytes, publisher GID [16 bytes]), or None if none is waiting.

        Raises:
            RuntimeError: rcl failed (the message names rcl's error).
        """
        ret = self._take(subscription_pointer, self._buf_ref, self._info_ref, None)
        if ret == _RCL_RET_OK:
            buf = self._buf
            return (ctypes.string_at(buf.buffer, buf.buffer_length),
                    ctypes.string_at(self._gid_addr, 16))
        if ret == _RCL_RET_SUBSCRIPTION_TAKE_FAILED:
            return None
        raise RuntimeError(f"rcl_take_serialized_message failed ({ret}): {self._error()}")

    def close(self) -> None:
        """Free the buffer (idempotent)."""
        if self._ready:
            self._ready = False
            self._rcutils.rcutils_uint8_array_fini(ctypes.byref(self._buf))


# --------------------------------------------------------------------------------------
# the recorder
# --------------------------------------------------------------------------------------
class Recorder:
    """An rclpy node recording raw CDR messages of ``topic_types`` into a new bag.

    Args:
        out: bag directory to create (must not exist).
        custom_data: bag ``custom_data`` (str -> str).
        topic_types: topic -> ROS type to record (default: :data:`RECORDED_TYPES`).
        context: rclpy context (initialized by the caller; None: rclpy's default).
        all_parameter_events: also keep declaration-only parameter events.
        node_name: name of the recorder node.
        members_file: the launch's ``{"nodes": {name: pid}}`` (may appear later); None:
            accept every publisher.
        start_on_clock: create the bag at the first accepted ``/clock`` (module docstring).
    """

    def __init__(self, out: Path | str, custom_data: Mapping[str, str], *,
                 topic_types: Mapping[str, str] | None = None, context: Any = None,
                 all_parameter_events: bool = False, node_name: str = NODE_NAME,
                 members_file: Path | str | None = None,
                 start_on_clock: bool = False) -> None:
        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
        from rclpy.node import Node
        from rclpy.qos import (
            DurabilityPolicy,
            HistoryPolicy,
            QoSProfile,
            ReliabilityPolicy,
            qos_profile_parameter_events,
        )

        self.out = Path(out)
        self.node_name = node_name
        self.topic_types = dict(topic_types if topic_types is not None else RECORDED_TYPES)
        self.all_parameter_events = all_parameter_events
        self.members_file = Path(members_file) if members_file is not None else None
        self.start_on_clock = bool(start_on_clock) and T.CLOCK in self.topic_types
        self.custom_data = dict(custom_data)
        self.error: BaseException | None = None
        self.skipped: dict[str, int] = {}
        self.restamped: dict[str, int] = {}
        #: dropped messages of publishers outside the launch, per topic
        self.foreign: dict[str, int] = {}
        self._foreign_gids: dict[bytes, list[Any]] = {}   # GID -> [topic, count, name]
        self.received: dict[str, int] = {t: 0 for t in self.topic_types}
        self._t0 = time.monotonic()
        self._t0_unix = time.time()
        #: topic -> [wall time of the first message, of the last] [s since start]
        self.arrivals: dict[str, list[float]] = {}
        self.last_clock_ns = 0
        self.writer: bagio.BagWriter | None = None
        self._written_since_flush = 0
        self._foreign_written = -1
        self._held: list[tuple[str, int, bytes]] = []    # before the bag exists
        self._held_counts: dict[str, int] = {}
        self._pending: list[tuple[str, bytes, bytes]] = []   # publishers not decided yet
        self._pending_since: dict[bytes, float] = {}
        self._verdict: dict[bytes, bool] = {}                 # GID -> accepted?
        self._members: dict[str, int] | None = None
        self._host: bytes | None = None
        self._host_known = False
        self._next_flush = self._t0 + FLUSH_PERIOD_S
        self._next_retry = self._t0
        self._subs: list[tuple[str, Any, int]] = []
        self._taker: RawTaker | None = None
        self._wait_set: Any = None
        self._yaml_qos: dict[str, str] = {}
        self.node: Any = None
        if self.out.exists() or self.out.is_symlink():
            raise bagio.BagExistsError(self.out)
        try:
            self.node = Node(node_name, context=context, start_parameter_services=False,
                             enable_rosout=False)
            # the nodes' QoS (redres_ros.common.RELIABLE_ALL): transient-local, so a
            # recorder that matches a writer late still gets every message from its history
            reliable = QoSProfile(history=HistoryPolicy.KEEP_ALL,
                                  reliability=ReliabilityPolicy.RELIABLE,
                                  durability=DurabilityPolicy.TRANSIENT_LOCAL)
            pe = qos_profile_parameter_events
            for topic, msgtype in self.topic_types.items():
                if topic == T.PARAMETER_EVENTS:
                    qos, self._yaml_qos[topic] = pe, bagio.qos_profiles_yaml(
                        history="keep_last", depth=int(pe.depth))
                else:
                    qos, self._yaml_qos[topic] = reliable, bagio.REDRES_QOS_PROFILES
                sub = self.node.create_subscription(message_class(msgtype), topic,
                                                    self._executor_callback, qos, raw=True)
                entry = (topic, sub, int(sub.handle.pointer))
                self._subs.append(entry)
            self._taker = RawTaker()
            self._wait_set = _rclpy.WaitSet(len(self._subs), 0, 0, 0, 0, 0,
                                            self.node.context.handle)
            if not self.start_on_clock:
                self._open_bag()
        except BaseException:
            self.close()
            raise

    # -- the bag ----------------------------------------------------------------------------
    def _custom(self) -> dict[str, str]:
        custom = dict(self.custom_data)
        if self.members_file is not None:
            custom[T.META_FOREIGN] = str(self.foreign_total)
        return custom

    def _open_bag(self) -> None:
        """Create the bag, register every topic, write what was held (in log-time order)."""
        writer = bagio.BagWriter(self.out, custom_data=self._custom(),
                                 flush_interval_s=FLUSH_PERIOD_S)
        self.writer = writer
        self._foreign_written = self.foreign_total
        for topic, msgtype in self.topic_types.items():
            writer.add_topic(topic, msgtype, self._yaml_qos[topic])
        held, self._held, self._held_counts = self._held, [], {}
        for topic, t, data in sorted(held, key=lambda m: m[1]):
            writer.write_raw(topic, t, data)
        self._written_since_flush += len(held)

    # -- taking -----------------------------------------------------------------------------
    def _executor_callback(self, _msg: Any) -> None:
        # only reached if somebody spins the node with an executor: such a message has no
        # publisher identity and cannot be recorded
        self.error = RuntimeError("the recorder's node was spun by an executor; use "
                                  "Recorder.spin_once")

    def spin_once(self, timeout_sec: float) -> None:
        """Wait up to ``timeout_sec`` for a message; then, :data:`TAKE_BATCH_S` later, take
        every waiting one of every topic; flush and look up held-back publishers when due."""
        if self.error is None and self._wait_set is not None:
            try:
                ws = self._wait_set
                ws.clear_entities()
                for _topic, sub, _ptr in self._subs:
                    ws.add_subscription(sub.handle)
                ws.wait(max(0, int(timeout_sec * 1e9)))
                if ws.get_ready_entities("subscription"):
                    time.sleep(TAKE_BATCH_S)
                    for entry in self._subs:
                        self._take_all(entry)
            except BaseException as err:  # keep the bag; the main loop stops and reports
                if self.error is None:
                    self.error = err
        self._periodic()

    def drain(self) -> int:
        """Take every message waiting in any subscription, without waiting; their number."""
        n = sum(self.received.values())
        if self.error is None:
            try:
                for entry in self._subs:
                    self._take_all(entry)
            except BaseException as err:
                if self.error is None:
                    self.error = err
        self._periodic()
        return sum(self.received.values()) - n

    def _take_all(self, entry: tuple[str, Any, int]) -> None:
        topic, sub, ptr = entry
        assert self._taker is not None
        take = self._taker.take
        with sub.handle:
            while self.error is None:
                got = take(ptr)
                if got is None:
                    return
                self._on_message(topic, got[0], got[1])

    def _on_message(self, topic: str, data: bytes, gid: bytes) -> None:
        try:
            self.received[topic] += 1
            now = time.monotonic()
            span = self.arrivals.get(topic)
            if span is None:
                self.arrivals[topic] = [now - self._t0, now - self._t0]
            else:
                span[1] = now - self._t0
            ok = self._verdict.get(gid)
            if ok is None:
                if gid not in self._pending_since:
                    ok = self._decide(topic, gid, force=False)
                if ok is None:
                    self._pending_since.setdefault(gid, now)
                    self._pending.append((topic, data, gid))
                    return
                self._verdict[gid] = ok
            if ok:
                self._record(topic, data)
            else:
                self._drop(topic, data, gid)
        except BaseException as err:  # keep the bag; the main loop stops and reports
            if self.error is None:
                self.error = err

    # -- identity ---------------------------------------------------------------------------
    def _graph_name(self, topic: str, gid: bytes) -> str | None:
        """The graph's node name of the publisher ``gid`` on ``topic`` (None: not known)."""
        for info in self.node.get_publishers_info_by_topic(topic):
            if bytes(info.endpoint_gid)[:16] == gid[:16]:
                name, ns = info.node_name, info.node_namespace
                if not name or name.startswith("_NODE_NAME_UNKNOWN"):
                    return None
                return name if ns in ("/", "") else f"{ns.rstrip('/')}/{name}"
        return None

    def _own_host(self) -> bytes | None:
        """Host id bytes of this process's GUIDs (from the recorder's own endpoints)."""
        if not self._host_known and self._subs:
            for info in self.node.get_subscriptions_info_by_topic(self._subs[0][0]):
                gid = bytes(info.endpoint_gid)
                if info.node_name == self.node_name and gid_pid16(gid) is not None:
                    self._host, self._host_known = gid[2:4], True
                    break
        return self._host

    def _decide(self, topic: str, gid: bytes, force: bool) -> bool | None:
        """Whether publisher ``gid`` belongs to the launch; None: not decidable yet (members
        file missing, node not named by the graph yet), unless ``force``."""
        if self.members_file is None:
            return True
        if self._members is None:
            self._members = read_members(self.members_file)
            if self._members is None:
                return False if force else None
        pid16 = gid_pid16(gid)
        names = {name for name, pid in self._members.items()
                 if pid16 is None or (pid & 0xFFFF) == pid16}
        if not names:
            return False
        host = self._own_host() if pid16 is not None else None
        if host is not None and gid[2:4] != host:
            return False
        name = self._graph_name(topic, gid)
        if name is None:
            # the process is one of the launch's (Fast DDS); the graph has not named the node
            return (pid16 is not None) if force else None
        return name in names

    def _name_foreign(self) -> None:
        """Look up the node names of foreign publishers the graph had not named yet."""
        for gid, entry in self._foreign_gids.items():
            if entry[2] is None and self.node is not None:
                entry[2] = self._graph_name(entry[0], gid)

    @property
    def foreign_sources(self) -> dict[str, int]:
        """Dropped messages per foreign publisher process and node: ``"/node (pid % 65536 =
        N)"`` (``unnamed node`` if the graph never named it)."""
        sources: dict[str, int] = {}
        for gid, (_topic, count, name) in self._foreign_gids.items():
            pid16 = gid_pid16(gid)
            label = (f"/{name.lstrip('/')}" if name else "unnamed node") + (
                f" (pid % 65536 = {pid16})" if pid16 is not None else f" (gid {gid.hex()})")
            sources[label] = sources.get(label, 0) + count
        return sources

    def _resolve_pending(self, force: bool) -> None:
        now = time.monotonic()
        decided: dict[bytes, bool] = {}
        first_topic = {}
        for topic, _data, gid in self._pending:
            first_topic.setdefault(gid, topic)
        for gid, since in list(self._pending_since.items()):
            ok = self._decide(first_topic.get(gid, T.CLOCK), gid,
                              force=force or now - since >= PENDING_MAX_S)
            if ok is not None:
                decided[gid] = self._verdict[gid] = ok
                del self._pending_since[gid]
        if not decided:
            return
        keep = []
        for topic, data, gid in self._pending:
            ok = decided.get(gid)
            if ok is None:
                keep.append((topic, data, gid))
            elif ok:
                self._record(topic, data)
            else:
                self._drop(topic, data, gid)
        self._pending = keep

    # -- writing ----------------------------------------------------------------------------
    def _record(self, topic: str, data: bytes) -> None:
        t = stamp_ns(data)
        if topic == T.CLOCK:
            if t > self.last_clock_ns:
                self.last_clock_ns = t
        elif t >= WALL_CLOCK_NS or t < 0:
            # a wall-clock stamp (plant node clock) or a forged negative one: log it at the
            # last simulated time instead of refusing (and losing) it
            t = self.last_clock_ns
            self.restamped[topic] = self.restamped.get(topic, 0) + 1
        if topic == T.PARAMETER_EVENTS and not self.all_parameter_events \
                and not _is_change(data):
            self.skipped[topic] = self.skipped.get(topic, 0) + 1
            return
        if self.writer is None:
            if topic != T.CLOCK:
                self._held.append((topic, t, data))
                self._held_counts[topic] = self._held_counts.get(topic, 0) + 1
                return
            self._open_bag()
            assert self.writer is not None
        self.writer.write_raw(topic, t, data)
        self._written_since_flush += 1

    def _drop(self, topic: str, data: bytes, gid: bytes) -> None:
        if topic == T.PARAMETER_EVENTS and not _is_change(data):
            return  # a foreign node's start-up declaration: nothing of the run
        self.foreign[topic] = self.foreign.get(topic, 0) + 1
        entry = self._foreign_gids.get(gid)
        if entry is None:
            self._foreign_gids[gid] = [topic, 1, self._graph_name(topic, gid)]
        else:
            entry[1] += 1

    def _periodic(self) -> None:
        now = time.monotonic()
        try:
            if now >= self._next_retry:
                self._next_retry = now + RETRY_PERIOD_S
                if self._pending_since:
                    self._resolve_pending(force=False)
                self._name_foreign()
            if now >= self._next_flush:
                self._next_flush = now + FLUSH_PERIOD_S
                self._flush()
        except BaseException as err:
            if self.error is None:
                self.error = err

    def _flush(self) -> None:
        writer = self.writer
        if writer is None or writer.closed or self.error is not None:
            return
        if self.members_file is not None and self.foreign_total != self._foreign_written:
            self._foreign_written = self.foreign_total
            writer.update_custom_data({T.META_FOREIGN: str(self.foreign_total)})
            self._written_since_flush = 0
        if self._written_since_flush:
            self._written_since_flush = 0
            writer.flush()

    # -- state ------------------------------------------------------------------------------
    @property
    def foreign_total(self) -> int:
        """Messages dropped because their publisher is outside the launch."""
        return sum(self.foreign.values())

    @property
    def counts(self) -> dict[str, int]:
        """Messages written into the bag per topic (zeros while it does not exist)."""
        if self.writer is None:
            return {t: 0 for t in self.topic_types}
        return self.writer.counts

    def accepted(self) -> dict[str, int]:
        """Messages of the launch's publishers kept per topic (written or held)."""
        counts = dict(self.counts)
        for topic, n in self._held_counts.items():
            counts[topic] = counts.get(topic, 0) + n
        return counts

    def reached(self, expected: Mapping[str, int]) -> bool:
        """Whether every expected count has been kept (or exceeded)."""
        counts = self.accepted()
        return all(counts.get(topic, 0) >= int(n) for topic, n in expected.items())

    def report(self) -> dict[str, Any]:
        """The final JSON report: bag (None if never created), counts, received, skipped,
        restamped, foreign (per topic, total, per publisher), held/pending, error."""
        return {"bag": None if self.writer is None else str(self.writer.path),
                "counts": self.counts,
                "received": dict(self.received), "skipped": dict(self.skipped),
                "started_unix": round(self._t0_unix, 3),
                "arrivals_s": {t: [round(a, 3), round(b, 3)]
                               for t, (a, b) in self.arrivals.items()},
                "restamped": dict(self.restamped),
                "identity_checked": self.members_file is not None,
                "foreign": dict(self.foreign), "foreign_total": self.foreign_total,
                "foreign_sources": self.foreign_sources,
                "held_discarded": dict(self._held_counts),
                "pending": len(self._pending),
                "error": None if self.error is None else f"{type(self.error).__name__}: "
                f"{self.error}"}

    def close(self) -> None:
        """Decide the held-back publishers, write the foreign count, destroy the node and
        close the bag (idempotent). Messages held for a bag that was never created (the run
        never started) are discarded (``held_discarded`` in the report)."""
        try:
            if self.node is not None:
                try:
                    if self._pending_since:
                        self._resolve_pending(force=True)
                    self._name_foreign()
                except BaseException as err:
                    if self.error is None:
                        self.error = err
            writer = self.writer
            if writer is not None and not writer.closed and self.members_file is not None:
                try:
                    writer.update_custom_data({T.META_FOREIGN: str(self.foreign_total)})
                except bagio.BagError as err:
                    if self.error is None:
                        self.error = err
        finally:
            try:
                if self._wait_set is not None:
                    self._wait_set.destroy_when_not_in_use()
                    self._wait_set = None
                if self.node is not None:
                    self.node.destroy_node()
                    self.node = None
                if self._taker is not None:
                    self._taker.close()
            finally:
                if self.writer is not None:
                    self.writer.close()


def _is_change(data: bytes) -> bool:
    """Whether a raw ParameterEvent changes or deletes a parameter (not only declares)."""
    from rcl_interfaces.msg import ParameterEvent
    from rclpy.serialization import deserialize_message

    try:
        msg = deserialize_message(bytes(data), ParameterEvent)
    except Exception:
        return True  # unknown: keep it
    return bool(msg.changed_parameters) or bool(msg.deleted_parameters)


# --------------------------------------------------------------------------------------
# process
# --------------------------------------------------------------------------------------
def _parse_args(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="python -m redres_recorder.recorder",
                                description="Record every redres topic into a bag.")
    p.add_argument("--out", required=True, help="bag directory to create")
    p.add_argument("--custom-data-file", help="JSON object str -> str for custom_data")
    p.add_argument("--ready-file", help="written once every subscription exists")
    p.add_argument("--expected-file", help="JSON {topic: count} to wait for when stopping")
    p.add_argument("--counts-file", help="write the final JSON report here")
    p.add_argument("--members-file",
                   help="JSON {\"nodes\": {name: pid}} of the launch (may appear later): "
                        "record only these nodes in these processes, count the rest")
    p.add_argument("--start-on-clock", action="store_true",
                   help="create the bag at the first accepted /clock (no run, no bag)")
    p.add_argument("--all-parameter-events", action="store_true",
                   help="also record parameter declarations (node start-up events)")
    p.add_argument("--topics", help="comma-separated subset of the contract's topics")
    p.add_argument("--node-name", default=NODE_NAME)
    return p.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    """Entry point of the recorder process; returns its exit code."""
    args = _parse_args(argv)
    stop = {"signals": 0}

    def on_signal(signum: int, _frame: Any) -> None:
        stop["signals"] += 1

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)

    custom: dict[str, str] = {}
    if args.custom_data_file:
        try:
            loaded = json.loads(Path(args.custom_data_file).read_text(encoding="utf-8"))
            if not isinstance(loaded, dict):
                raise ValueError("not a JSON object")
            custom = {str(k): str(v) for k, v in loaded.items()}
        except (OSError, ValueError) as err:
            print(f"redres recorder: error: custom data file {args.custom_data_file}: {err}",
                  file=sys.stderr)
            return 2
    topic_types = dict(RECORDED_TYPES)
    if args.topics:
        wanted = [t.strip() for t in args.topics.split(",") if t.strip()]
        unknown = [t for t in wanted if t not in RECORDED_TYPES]
        if unknown:
            print(f"redres recorder: error: unknown topics {unknown}", file=sys.stderr)
            return 2
        topic_types = {t: RECORDED_TYPES[t] for t in wanted}
    if args.members_file:
        try:
            read_members(Path(args.members_file))
        except ValueError as err:
            print(f"redres recorder: error: {err}", file=sys.stderr)
            return 2

    import rclpy
    from rclpy.signals import SignalHandlerOptions

    context = rclpy.Context()
    rclpy.init(args=[], context=context, signal_handler_options=SignalHandlerOptions.NO)
    rec: Recorder | None = None
    rc = 0
    try:
        try:
            rec = Recorder(args.out, custom, topic_types=topic_types, context=context,
                           all_parameter_events=args.all_parameter_events,
                           node_name=args.node_name, members_file=args.members_file,
                           start_on_clock=args.start_on_clock)
        except bagio.BagError as err:
            print(f"redres recorder: error: {err}", file=sys.stderr)
            return 2
        if args.ready_file:
            _write_json_atomic(Path(args.ready_file),
                               {"pid": os.getpid(), "node": args.node_name,
                                "topics": sorted(topic_types)})
        while not stop["signals"] and rec.error is None:
            rec.spin_once(0.05)
        # stopping: wait for what the publishers say they sent, or drain briefly
        expected: dict[str, int] | None = None
        if rec.error is None and args.expected_file:
            expected = _wait_for_file(Path(args.expected_file), 0.0)
        deadline = time.monotonic() + (EXPECTED_WAIT_S if expected is not None else DRAIN_S)
        first = stop["signals"]
        while rec.error is None and stop["signals"] == first and time.monotonic() < deadline:
            rec.drain()
            if expected is not None and rec.reached(expected):
                break
            rec.spin_once(0.02)
    finally:
        if rec is not None:
            try:
                rec.close()
            except bagio.BagError as err:
                if rec.error is None:
                    rec.error = err
            report = rec.report()
            if rec.error is not None:
                rc = 1
                print(f"redres recorder: error: {report['error']}", file=sys.stderr)
            print(json.dumps(report), flush=True)
            if args.counts_file:
                try:
                    _write_json_atomic(Path(args.counts_file), report)
                except OSError as err:
                    print(f"redres recorder: error: counts file: {err}", file=sys.stderr)
                    rc = 1
        rclpy.try_shutdown(context=context)
    return rc


def _wait_for_file(path: Path, timeout: float) -> dict[str, int] | None:
    """The JSON {topic: count} at ``path`` if it appears within ``timeout`` s, else None."""
    deadline = time.monotonic() + timeout
    while True:
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
            if isinstance(data, dict):
                return {str(k): int(v) for k, v in data.items()
                        if isinstance(v, (int, float)) and math.isfinite(v)}
            return None
        except FileNotFoundError:
            pass
        except (OSError, ValueError):
            return None
        if time.monotonic() >= deadline:
            return None
        time.sleep(0.01)


if __name__ == "__main__":
    sys.exit(main())
