"""Bag I/O of redres: rosbag2 (metadata version 9) directories holding one MCAP file.

Layout (docs/design.md, "Bags")::

    <bag>/metadata.yaml          rosbag2_bagfile_information, version 9
    <bag>/<bag name>_0.mcap      profile "ros2", schemas "ros2msg", messages CDR

Writing uses :class:`mcap.writer.Writer` directly (not rosbags' writer) so that chunks are
small, are closed and the file flushed on a size *or* time budget, and a preliminary
``metadata.yaml`` exists from the start: a recorder killed with SIGKILL loses at most the
chunk in progress, and :func:`repair_bag` turns what is left into a valid bag.

Reading uses :class:`rosbags.highlevel.AnyReader` for the bag and its embedded message
definitions, but decodes with rosbags' generated CDR functions directly, which (unlike
``AnyReader.deserialize``) accepts the trailing bytes that rclpy/rmw_fastrtps put after
messages containing empty sequences (see "Pitfalls" below).

Units: every time is integer nanoseconds of simulated time (``*_ns``) unless it is a float
in seconds (``t``), always computed as ``t_ns * 1e-9``; joint values are rad, rad/s and
N·m; task values m, m/s, m/s².

Pitfalls this module takes care of:

* rosbags serializes primitive sequences with ``numpy.ndarray.view(uint8)``: a list, or an
  array of the wrong dtype, fails or (same item size, e.g. int64 for float64) silently
  writes wrong bytes.  The message helpers below always build arrays of the declared dtype.
* rclpy (rmw_fastrtps) serializes messages with empty sequences with up to 8 extra bytes
  at the end (and uninitialised padding bytes).  ``Typestore.deserialize_cdr`` and
  ``AnyReader.deserialize`` reject those ("CDR message size mismatch");
  every ``ParameterEvent`` published by rclpy has empty sequences.  :func:`decode_cdr`
  accepts them.  Compare decoded values, never serialized bytes, between rclpy and rosbags.
* ``AnyReader`` matches the connections listed in ``metadata.yaml`` with the MCAP channels
  by topic, type *and* QoS profiles, and checks the RIHS01 type hash against the embedded
  definition: both are written from the same values here.
"""

from __future__ import annotations

import io
import mmap
import os
import struct
import threading
import time
import zlib
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from types import TracebackType
from typing import Any, Callable, Literal, Union

import numpy as np
import yaml
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel as McapChannel
from mcap.records import Chunk as McapChunk
from mcap.records import Header as McapHeader
from mcap.records import Message as McapMessage
from mcap.records import Metadata as McapMetadata
from mcap.records import Schema as McapSchema
from mcap.stream_reader import CRCValidationError, breakup_chunk
from mcap.writer import CompressionType, IndexType
from mcap.writer import Writer as McapWriter
from redres_core import topics as T
from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.typesys import Stores, get_typestore

from redres_core.errors import RedresError

__all__ = [
    "BagData",
    "BagError",
    "BagExistsError",
    "BagFormatError",
    "BagWriteError",
    "BagWriter",
    "ControllerStateSeries",
    "DiagnosticRecord",
    "JointStateSeries",
    "ParameterValueT",
    "REDRES_QOS_PROFILES",
    "ReferenceSeries",
    "RepairReport",
    "clock",
    "decode_cdr",
    "diagnostic_array",
    "is_complete",
    "joint_state",
    "parameter_event",
    "qos_profiles_yaml",
    "read_bag",
    "reference",
    "repair_bag",
    "typestore",
]

# --------------------------------------------------------------------------------------
# errors
# --------------------------------------------------------------------------------------


class BagError(RedresError):
    """Root of every error raised on purpose by :mod:`redres_bag.bagio`."""


class BagExistsError(BagError):
    """The bag directory to create exists already (bags are never overwritten).

    Attributes:
        path: the existing path.
    """

    def __init__(self, path: Path) -> None:
        super().__init__(f"{path}: bag exists already, not overwriting")
        self.path = Path(path)


class BagFormatError(BagError):
    """A path is not a (complete, readable) redres bag, or lacks required content.

    Attributes:
        path: the bag (or file) at fault.
        problem: what is wrong, one line.
    """

    def __init__(self, path: Path | str, problem: str) -> None:
        super().__init__(f"{path}: {problem}")
        self.path = Path(path)
        self.problem = problem


class BagWriteError(BagError):
    """A write cannot be done (writer closed, unknown topic, unserializable message, I/O)."""


# --------------------------------------------------------------------------------------
# constants and shared helpers
# --------------------------------------------------------------------------------------

MCAP_MAGIC = b"\x89MCAP0\r\n"
_FOOTER_LEN = 1 + 8 + 20  # opcode, length, summary_start, summary_offset_start, crc
ROS_DISTRO = "jazzy"
METADATA_VERSION = 9
#: name of the MCAP metadata record carrying ``custom_data``.
MCAP_METADATA_NAME = "redres"
LIBRARY = "redres"
_INFINITE = {"sec": 9223372036, "nsec": 854775807}  # rmw's "infinite" duration

ParameterValueT = Union[bool, int, float, str]

_U64 = struct.Struct("<Q")
_BQ = struct.Struct("<BQ")


@lru_cache(maxsize=1)
def typestore() -> Any:
    """The rosbags ROS 2 Jazzy typestore used for message definitions and CDR.

    Build messages with ``typestore().types['sensor_msgs/msg/JointState'](...)`` or, better,
    with the helpers of this module, which fill every field with the right dtype.
    """
    return get_typestore(Stores.ROS2_JAZZY)


def qos_profiles_yaml(
    *,
    reliability: Literal["reliable", "best_effort"] = "reliable",
    history: Literal["keep_all", "keep_last"] = "keep_all",
    depth: int = 0,
    durability: Literal["volatile", "transient_local"] = "volatile",
) -> str:
    """One offered QoS profile serialized the way rosbag2 Jazzy (version 9) does.

    Deadline, lifespan and liveliness lease are rmw's "infinite"; liveliness automatic.
    The result is the value of the MCAP channel metadata ``offered_qos_profiles``; the same
    profile appears as a YAML list in ``metadata.yaml``.
    """
    profile = {
        "history": history,
        "depth": int(depth),
        "reliability": reliability,
        "durability": durability,
        "deadline": dict(_INFINITE),
        "lifespan": dict(_INFINITE),
        "liveliness": "automatic",
        "liveliness_lease_duration": dict(_INFINITE),
        "avoid_ros_namespace_conventions": False,
    }
    return yaml.safe_dump([profile], sort_keys=False, default_flow_style=False).strip()


#: QoS of every redres topic per docs/design.md: reliable, KEEP_ALL, transient-local.
REDRES_QOS_PROFILES: str = qos_profiles_yaml(durability="transient_local")


_Loader = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


class _Dumper(getattr(yaml, "CSafeDumper", yaml.SafeDumper)):  # type: ignore[misc]
    """YAML dumper writing multi-line strings (the scenario YAML) as literal blocks."""


def _str_representer(dumper: Any, data: str) -> yaml.ScalarNode:
    style = "|" if "\n" in data else None
    return dumper.represent_scalar("tag:yaml.org,2002:str", data, style=style)


_Dumper.add_representer(str, _str_representer)


def _dump_yaml(data: object) -> str:
    return yaml.dump(data, Dumper=_Dumper, sort_keys=False, default_flow_style=False,
                     allow_unicode=True, width=1_000_000)


def _write_text_atomic(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` via a temporary file and rename (never half a file)."""
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", encoding="utf-8") as fh:
        fh.write(text)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def _parse_qos(profiles: str) -> list[dict[str, Any]]:
    """The QoS YAML string as the list written to ``metadata.yaml`` ([] for "")."""
    if not profiles.strip():
        return []
    loaded = yaml.load(profiles, Loader=_Loader)  # noqa: S506 (a safe loader)
    if not isinstance(loaded, list) or not all(isinstance(x, dict) for x in loaded):
        raise ValueError("offered_qos_profiles must be a YAML list of mappings")
    return loaded


@dataclass
class _TopicInfo:
    name: str
    msgtype: str
    qos: str
    type_hash: str
    count: int = 0


def _bag_metadata(
    *,
    mcap_name: str,
    topics: Iterable[_TopicInfo],
    start_ns: int | None,
    end_ns: int | None,
    custom_data: Mapping[str, str],
) -> dict[str, Any]:
    """The ``rosbag2_bagfile_information`` mapping (version 9) of a one-file MCAP bag."""
    topics = list(topics)
    count = sum(t.count for t in topics)
    start = int(start_ns) if start_ns is not None and count else 0
    known = start_ns is not None and end_ns is not None and count
    duration = int(end_ns - start_ns) if known else 0  # type: ignore[operator]
    return {
        "version": METADATA_VERSION,
        "storage_identifier": "mcap",
        "duration": {"nanoseconds": duration},
        "starting_time": {"nanoseconds_since_epoch": start},
        "message_count": count,
        "topics_with_message_count": [
            {
                "topic_metadata": {
                    "name": t.name,
                    "type": t.msgtype,
                    "serialization_format": "cdr",
                    "offered_qos_profiles": _parse_qos(t.qos),
                    "type_description_hash": t.type_hash,
                },
                "message_count": t.count,
            }
            for t in topics
        ],
        "compression_format": "",
        "compression_mode": "",
        "relative_file_paths": [mcap_name],
        "files": [
            {
                "path": mcap_name,
                "starting_time": {"nanoseconds_since_epoch": start},
                "duration": {"nanoseconds": duration},
                "message_count": count,
            }
        ],
        "custom_data": dict(custom_data),
        "ros_distro": ROS_DISTRO,
    }


def _metadata_yaml(info: Mapping[str, Any]) -> str:
    return _dump_yaml({"rosbag2_bagfile_information": dict(info)})


def _check_custom_data(custom_data: Mapping[str, str]) -> dict[str, str]:
    bad = [k for k, v in custom_data.items() if not isinstance(k, str) or not isinstance(v, str)]
    if bad:
        raise BagWriteError(f"custom_data keys and values must be str; not so for {bad!r}")
    return dict(custom_data)


# --------------------------------------------------------------------------------------
# writer
# --------------------------------------------------------------------------------------

_MESSAGE_OVERHEAD = 1 + 8 + 2 + 4 + 8 + 8  # opcode, length, channel, sequence, log, publish


class BagWriter:
    """Crash-tolerant writer of a redres bag (rosbag2 v9 directory, one MCAP file).

    Args:
        path: bag directory to create; must not exist (:class:`BagExistsError`).
        custom_data: ``custom_data`` of ``metadata.yaml`` and of the MCAP metadata record
            ``redres`` (str -> str; ``redres.params``, ``redres.scenario``, ...).
        chunk_size: a chunk is closed and the file flushed once the chunk holds more than
            this many bytes [bytes] (uncompressed records).
        flush_interval_s: ... or once this much wall-clock time [s] has elapsed since the last
            flush (checked on every write; ``None``: size only).  If writes may stop while
            data is pending, use ``flush_thread`` or call :meth:`flush` from a timer.
        compression: chunk compression, ``"none"`` (default, like rosbag2) or ``"zstd"``.
        fsync: also ``os.fsync`` on every flush (protects against power loss, not needed
            for SIGKILL; costs a disk sync per chunk).
        flush_thread: run a daemon thread that flushes pending data every
            ``flush_interval_s`` even when no writes arrive (e.g. a stalled graph), so the
            time bound holds in wall time.  Requires ``flush_interval_s``.

    On SIGKILL the bag keeps every chunk flushed so far: at most the chunk in progress is
    lost (<= ``chunk_size`` bytes of message records, and less than ``flush_interval_s`` of
    wall time as long as writes keep coming or ``flush_thread`` is on), and
    :func:`repair_bag` makes the rest readable again.

    Thread-safe: one lock serializes writes (callable from executor callbacks).
    Use as a context manager; on an exception inside ``with`` the bag is still closed
    cleanly with the data written so far.
    """

    def __init__(
        self,
        path: Path | str,
        *,
        custom_data: Mapping[str, str],
        chunk_size: int = 64 * 1024,
        flush_interval_s: float | None = 0.5,
        compression: Literal["none", "zstd"] = "none",
        fsync: bool = False,
        flush_thread: bool = False,
    ) -> None:
        self.path = Path(path)
        if self.path.exists() or self.path.is_symlink():
            raise BagExistsError(self.path)
        if chunk_size <= 0:
            raise BagWriteError(f"chunk_size must be > 0 bytes, got {chunk_size}")
        if flush_interval_s is not None and not flush_interval_s > 0:
            raise BagWriteError(f"flush_interval_s must be > 0 s or None, got {flush_interval_s}")
        if flush_thread and flush_interval_s is None:
            raise BagWriteError("flush_thread needs a flush_interval_s")
        if compression not in ("none", "zstd"):
            raise BagWriteError(f"compression must be 'none' or 'zstd', got {compression!r}")
        self.custom_data: dict[str, str] = _check_custom_data(custom_data)
        self.chunk_size = int(chunk_size)
        self.flush_interval_s = flush_interval_s
        self.fsync = fsync
        self._ts = typestore()
        self._lock = threading.Lock()
        self._topics: dict[str, _TopicInfo] = {}
        self._channel_ids: dict[str, int] = {}
        self._schema_ids: dict[str, int] = {}
        self._start_ns: int | None = None
        self._end_ns: int | None = None
        self._pending = 0  # bytes in the chunk in progress
        self._closed = False

        try:
            self.path.mkdir(parents=True)
        except FileExistsError as err:
            raise BagExistsError(self.path) from err
        except OSError as err:
            raise BagWriteError(f"{self.path}: cannot create bag directory: {err}") from err
        self.mcap_path = self.path / f"{self.path.name}_0.mcap"
        self.metadata_path = self.path / "metadata.yaml"
        try:
            self._file = open(self.mcap_path, "xb")  # noqa: SIM115 (closed in close())
            self._writer = McapWriter(
                self._file,
                chunk_size=2**62,  # chunks are closed by this class (see _write_locked)
                compression=CompressionType.ZSTD if compression == "zstd" else CompressionType.NONE,
                index_types=IndexType.ALL,
                repeat_channels=True,
                repeat_schemas=True,
                use_chunking=True,
                use_statistics=True,
                use_summary_offsets=True,
                enable_crcs=True,
            )
            self._writer.start(profile="ros2", library=LIBRARY)
            self._writer.add_metadata(MCAP_METADATA_NAME, dict(self.custom_data))
            self._file.flush()
            self._write_metadata_yaml()
        except (OSError, McapError) as err:
            raise BagWriteError(f"{self.path}: cannot start bag: {err}") from err
        self._last_flush = time.monotonic()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        if flush_thread:
            self._thread = threading.Thread(target=self._flush_loop, daemon=True,
                                            name=f"bagflush:{self.path.name}")
            self._thread.start()

    def _flush_loop(self) -> None:
        assert self.flush_interval_s is not None
        while not self._stop.wait(self.flush_interval_s / 2):
            with self._lock:
                if self._closed:
                    return
                if self._pending and time.monotonic() - self._last_flush >= self.flush_interval_s:
                    try:
                        self._flush_locked()
                    except BagWriteError:
                        return  # the next write or close() reports the I/O error

    # -- registration ------------------------------------------------------------------

    def add_topic(self, topic: str, msgtype: str, qos_profiles: str = REDRES_QOS_PROFILES) -> int:
        """Register ``topic`` of ROS type ``msgtype`` (e.g. ``sensor_msgs/msg/JointState``).

        Writes the ``ros2msg`` schema (once per type) and the channel, with channel metadata
        ``offered_qos_profiles`` (rosbag2 YAML string, default: the design's reliable /
        KEEP_ALL / volatile; ``""`` for none) and ``topic_type_hash`` (RIHS01).
        Registering the same topic again with the same type returns the same channel id.

        Returns:
            the MCAP channel id.
        """
        with self._lock:
            self._check_open()
            if topic in self._topics:
                if self._topics[topic].msgtype != msgtype:
                    raise BagWriteError(
                        f"topic {topic} registered as {self._topics[topic].msgtype}, not {msgtype}")
                return self._channel_ids[topic]
            try:
                _parse_qos(qos_profiles)
            except (yaml.YAMLError, ValueError) as err:
                raise BagWriteError(f"topic {topic}: bad offered_qos_profiles: {err}") from err
            try:
                msgdef, _ = self._ts.generate_msgdef(msgtype, ros_version=2)
                type_hash = self._ts.hash_rihs01(msgtype)
            except Exception as err:  # rosbags raises TypesysError/KeyError for unknown types
                raise BagWriteError(f"topic {topic}: unknown message type {msgtype!r}") from err
            try:
                if msgtype not in self._schema_ids:
                    data = msgdef.encode()
                    self._schema_ids[msgtype] = self._writer.register_schema(
                        name=msgtype, encoding="ros2msg", data=data)
                    self._pending += 9 + 2 + 12 + len(msgtype) + len(data)
                meta = {"offered_qos_profiles": qos_profiles, "topic_type_hash": type_hash}
                cid = self._writer.register_channel(
                    topic=topic, message_encoding="cdr",
                    schema_id=self._schema_ids[msgtype], metadata=meta)
                self._pending += 9 + 16 + len(topic) + sum(8 + len(k) + len(v)
                                                           for k, v in meta.items())
                self._topics[topic] = _TopicInfo(topic, msgtype, qos_profiles, type_hash)
                self._channel_ids[topic] = cid
                self._write_metadata_yaml()
            except OSError as err:
                raise BagWriteError(f"{self.path}: cannot add topic {topic}: {err}") from err
            return cid

    # -- writing ------------------------------------------------------------------------

    def write_raw(self, topic: str, log_time_ns: int, data: bytes | bytearray | memoryview) -> None:
        """Append one CDR-serialized message (e.g. from rclpy) to ``topic``.

        Args:
            topic: a topic registered with :meth:`add_topic`.
            log_time_ns: log time [ns] (redres: the simulated time of the message, >= 0).
            data: CDR bytes including the 4-byte encapsulation header.
        """
        with self._lock:
            self._write_locked(topic, log_time_ns, data)

    def write(self, topic: str, log_time_ns: int, msg: object) -> None:
        """Serialize a rosbags message object (see the helpers) and append it to ``topic``.

        Args:
            topic: a topic registered with :meth:`add_topic`.
            log_time_ns: log time [ns].
            msg: message built from :func:`typestore` types, of the topic's type.
        """
        info = self._topics.get(topic)
        if info is None:
            raise BagWriteError(f"topic {topic} was not added to {self.path}")
        have = getattr(msg, "__msgtype__", type(msg).__name__)
        if have != info.msgtype:
            raise BagWriteError(f"topic {topic} carries {info.msgtype}, got a {have} "
                                "(rclpy messages: use write_raw(topic, t, serialize_message(msg)))")
        try:
            data = self._ts.serialize_cdr(msg, info.msgtype)
        except Exception as err:  # wrong field types surface as TypeError/ValueError/struct.error
            raise BagWriteError(f"topic {topic}: cannot serialize {info.msgtype}: {err}") from err
        with self._lock:
            self._write_locked(topic, log_time_ns, data)

    def _write_locked(self, topic: str, log_time_ns: int,
                      data: bytes | bytearray | memoryview) -> None:
        self._check_open()
        cid = self._channel_ids.get(topic)
        if cid is None:
            raise BagWriteError(f"topic {topic} was not added to {self.path}")
        t = int(log_time_ns)
        if t < 0 or t >= 2**64:
            raise BagWriteError(f"topic {topic}: log time {log_time_ns} ns out of range")
        payload = bytes(data)
        try:
            self._writer.add_message(channel_id=cid, log_time=t, data=payload, publish_time=t,
                                     sequence=0)
        except (OSError, McapError) as err:
            raise BagWriteError(f"{self.path}: write to {topic} failed: {err}") from err
        self._topics[topic].count += 1
        self._start_ns = t if self._start_ns is None else min(self._start_ns, t)
        self._end_ns = t if self._end_ns is None else max(self._end_ns, t)
        self._pending += _MESSAGE_OVERHEAD + len(payload)
        if self._pending > self.chunk_size or (
            self.flush_interval_s is not None
            and time.monotonic() - self._last_flush >= self.flush_interval_s
        ):
            self._flush_locked()

    def flush(self) -> None:
        """Close the chunk in progress (if it holds messages) and flush the file to the OS."""
        with self._lock:
            if not self._closed:
                self._flush_locked()

    def _flush_locked(self) -> None:
        try:
            self._writer.flush()  # finalizes the chunk (+ message indexes), flushes the stream
            if self.fsync:
                os.fsync(self._file.fileno())
        except OSError as err:
            raise BagWriteError(f"{self.path}: flush failed: {err}") from err
        self._pending = 0
        self._last_flush = time.monotonic()

    def update_custom_data(self, updates: Mapping[str, str]) -> None:
        """Add or change ``custom_data`` entries (e.g. a count known only at the end): in
        ``metadata.yaml`` now and in a new MCAP metadata record ``redres`` with the whole
        ``custom_data`` (readers and :func:`repair_bag` take the last such record)."""
        checked = _check_custom_data(updates)
        with self._lock:
            self._check_open()
            self.custom_data.update(checked)
            self._flush_locked()  # the chunk in progress first: records stay in order
            try:
                self._writer.add_metadata(MCAP_METADATA_NAME, dict(self.custom_data))
                self._write_metadata_yaml()
            except (OSError, McapError) as err:
                raise BagWriteError(f"{self.path}: cannot update custom_data: {err}") from err

    # -- state --------------------------------------------------------------------------

    @property
    def counts(self) -> dict[str, int]:
        """Messages written so far per topic."""
        with self._lock:
            return {name: t.count for name, t in self._topics.items()}

    @property
    def closed(self) -> bool:
        """Whether :meth:`close` has run."""
        return self._closed

    def _check_open(self) -> None:
        if self._closed:
            raise BagWriteError(f"{self.path}: bag writer is closed")

    def _info(self) -> dict[str, Any]:
        return _bag_metadata(mcap_name=self.mcap_path.name, topics=self._topics.values(),
                             start_ns=self._start_ns, end_ns=self._end_ns,
                             custom_data=self.custom_data)

    def _write_metadata_yaml(self) -> None:
        _write_text_atomic(self.metadata_path, _metadata_yaml(self._info()))

    # -- closing ------------------------------------------------------------------------

    def close(self) -> None:
        """Finish the MCAP (last chunk, summary, indexes, footer) and write the final
        ``metadata.yaml`` (true counts, start, duration).  Idempotent."""
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join()
        with self._lock:
            if self._closed:
                return
            self._closed = True
            try:
                self._writer.flush()
                info = self._info()
                self._writer.add_metadata(
                    "rosbag2", {"serialized_metadata": _dump_yaml(info).strip()})
                self._writer.finish()
                self._file.flush()
                os.fsync(self._file.fileno())
            except (OSError, McapError) as err:
                raise BagWriteError(f"{self.path}: cannot finish MCAP file: {err}") from err
            finally:
                self._file.close()
            try:
                _write_text_atomic(self.metadata_path, _metadata_yaml(info))
            except OSError as err:
                raise BagWriteError(f"{self.path}: cannot write metadata.yaml: {err}") from err

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> Literal[False]:
        self.close()
        return False


# --------------------------------------------------------------------------------------
# message helpers (rosbags objects, no rclpy)
# --------------------------------------------------------------------------------------


def _f64(values: Iterable[float] | np.ndarray, what: str, n: int | None = None) -> np.ndarray:
    arr = np.ascontiguousarray(np.asarray(values, dtype=np.float64).reshape(-1))
    if n is not None and arr.shape[0] != n:
        raise ValueError(f"{what}: expected {n} values, got {arr.shape[0]}")
    return arr


def _time_msg(stamp_ns: int) -> Any:
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    if not -(2**31) <= sec < 2**31:
        raise ValueError(f"stamp {stamp_ns} ns does not fit builtin_interfaces/Time")
    return typestore().types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec)


def _duration_msg(ns: int) -> Any:
    sec, nsec = divmod(int(ns), 1_000_000_000)
    if not -(2**31) <= sec < 2**31:
        raise ValueError(f"duration {ns} ns does not fit builtin_interfaces/Duration")
    return typestore().types["builtin_interfaces/msg/Duration"](sec=sec, nanosec=nsec)


def _header(stamp_ns: int, frame_id: str = "") -> Any:
    return typestore().types["std_msgs/msg/Header"](stamp=_time_msg(stamp_ns), frame_id=frame_id)


def clock(stamp_ns: int) -> Any:
    """``rosgraph_msgs/msg/Clock`` at ``stamp_ns`` [ns]."""
    return typestore().types["rosgraph_msgs/msg/Clock"](clock=_time_msg(stamp_ns))


def joint_state(
    stamp_ns: int,
    names: Sequence[str],
    position: Iterable[float] | np.ndarray,
    velocity: Iterable[float] | np.ndarray,
    effort: Iterable[float] | np.ndarray,
    frame_id: str = "",
) -> Any:
    """``sensor_msgs/msg/JointState`` with every array of length ``len(names)``.

    Args:
        stamp_ns: header stamp [ns].
        names: joint (or, for controller_state, field) names.
        position: [rad] (or field values), velocity: [rad/s], effort: [N·m].
    """
    n = len(names)
    return typestore().types["sensor_msgs/msg/JointState"](
        header=_header(stamp_ns, frame_id),
        name=[str(x) for x in names],
        position=_f64(position, "position", n),
        velocity=_f64(velocity, "velocity", n),
        effort=_f64(effort, "effort", n),
    )


def reference(
    stamp_ns: int,
    rd: Iterable[float] | np.ndarray,
    rd_dot: Iterable[float] | np.ndarray,
    rd_ddot: Iterable[float] | np.ndarray,
    s: float,
    sdot: float,
) -> Any:
    """``trajectory_msgs/msg/JointTrajectory`` of ``/redres/reference`` (docs/design.md).

    Args:
        stamp_ns: the time the sample is for [ns] (also ``time_from_start``).
        rd: r_d [m], rd_dot: ṙ_d [m/s], rd_ddot: r̈_d [m/s²], each [x, y].
        s: path parameter [-], sdot: its rate [1/s]; carried in ``effort`` as [s, ṡ].
    """
    ts = typestore()
    point = ts.types["trajectory_msgs/msg/JointTrajectoryPoint"](
        positions=_f64(rd, "rd", 2),
        velocities=_f64(rd_dot, "rd_dot", 2),
        accelerations=_f64(rd_ddot, "rd_ddot", 2),
        effort=_f64([s, sdot], "[s, sdot]", 2),
        time_from_start=_duration_msg(stamp_ns),
    )
    return ts.types["trajectory_msgs/msg/JointTrajectory"](
        header=_header(stamp_ns), joint_names=list(T.TASK_AXES_NAMES), points=[point])


def _parameter_value(name: str, value: ParameterValueT) -> Any:
    ts = typestore()
    kinds = ts.types["rcl_interfaces/msg/ParameterType"]
    fields: dict[str, Any] = {
        "type": kinds.PARAMETER_NOT_SET, "bool_value": False, "integer_value": 0,
        "double_value": 0.0, "string_value": "",
        "byte_array_value": np.zeros(0, dtype=np.uint8),
        "bool_array_value": np.zeros(0, dtype=np.bool_),
        "integer_array_value": np.zeros(0, dtype=np.int64),
        "double_array_value": np.zeros(0, dtype=np.float64),
        "string_array_value": [],
    }
    if isinstance(value, (bool, np.bool_)):
        fields.update(type=kinds.PARAMETER_BOOL, bool_value=bool(value))
    elif isinstance(value, (int, np.integer)):
        if not -(2**63) <= int(value) < 2**63:
            raise ValueError(f"parameter {name}: {value} does not fit int64")
        fields.update(type=kinds.PARAMETER_INTEGER, integer_value=int(value))
    elif isinstance(value, (float, np.floating)):
        fields.update(type=kinds.PARAMETER_DOUBLE, double_value=float(value))
    elif isinstance(value, str):
        fields.update(type=kinds.PARAMETER_STRING, string_value=value)
    else:
        raise ValueError(f"parameter {name}: unsupported value type {type(value).__name__}")
    return ts.types["rcl_interfaces/msg/ParameterValue"](**fields)


def parameter_event(stamp_ns: int, node: str, changed: Mapping[str, ParameterValueT]) -> Any:
    """``rcl_interfaces/msg/ParameterEvent``: ``changed`` as ``changed_parameters``.

    Args:
        stamp_ns: event stamp [ns].
        node: fully qualified node name, e.g. ``/redres_controller``.
        changed: name -> bool | int | float | str (type set accordingly; bool before int).
    """
    ts = typestore()
    param = ts.types["rcl_interfaces/msg/Parameter"]
    return ts.types["rcl_interfaces/msg/ParameterEvent"](
        stamp=_time_msg(stamp_ns),
        node=node,
        new_parameters=[],
        changed_parameters=[param(name=k, value=_parameter_value(k, v))
                            for k, v in changed.items()],
        deleted_parameters=[],
    )


def diagnostic_array(
    stamp_ns: int,
    statuses: Sequence[tuple[int, str, str, Mapping[str, str]]],
    hardware_id: str = "",
) -> Any:
    """``diagnostic_msgs/msg/DiagnosticArray`` from ``(level, name, message, values)`` tuples.

    ``level``: 0 OK, 1 WARN, 2 ERROR, 3 STALE.
    """
    ts = typestore()
    kv = ts.types["diagnostic_msgs/msg/KeyValue"]
    status = ts.types["diagnostic_msgs/msg/DiagnosticStatus"]
    return ts.types["diagnostic_msgs/msg/DiagnosticArray"](
        header=_header(stamp_ns),
        status=[
            status(level=int(level), name=name, message=message, hardware_id=hardware_id,
                   values=[kv(key=str(k), value=str(v)) for k, v in values.items()])
            for level, name, message, values in statuses
        ],
    )


# --------------------------------------------------------------------------------------
# decoding
# --------------------------------------------------------------------------------------


def decode_cdr(rawdata: bytes | memoryview, msgtype: str, store: Any | None = None) -> Any:
    """Decode CDR bytes into a rosbags message object, tolerating trailing bytes.

    Unlike ``Typestore.deserialize_cdr`` this accepts the extra bytes rclpy/rmw_fastrtps
    appends after messages with empty sequences (e.g. every ``ParameterEvent``).

    Raises:
        ValueError: not CDR, or too short for the type.
    """
    return _decoder(store or typestore(), msgtype)(rawdata)


def _decoder(store: Any, msgtype: str) -> Callable[[bytes | memoryview], Any]:
    msgdef = store.get_msgdef(msgtype)
    le, be, cls = msgdef.deserialize_cdr_le, msgdef.deserialize_cdr_be, msgdef.cls

    def decode(raw: bytes | memoryview) -> Any:
        if len(raw) < 4 or raw[0] != 0 or raw[1] not in (0, 1):
            raise ValueError("not CDR (bad encapsulation header)")
        try:
            msg, _ = (le if raw[1] else be)(memoryview(raw)[4:], 0, cls, store)
        except (struct.error, IndexError, UnicodeDecodeError) as err:
            raise ValueError(f"truncated or corrupt {msgtype}: {err}") from err
        return msg

    return decode


@dataclass
class JointStateSeries:
    """A ``sensor_msgs/JointState`` topic as arrays (N messages, n joints).

    Attributes:
        t_ns: header stamps [ns], shape (N,), int64.
        t: header stamps [s] (``t_ns * 1e-9``), shape (N,).
        names: joint names (of the first message; all messages must agree).
        position: (N, n) [rad]; velocity: (N, n) [rad/s]; effort: (N, n) [N·m].
            A message whose array has another length gives a NaN row.
    """

    t_ns: np.ndarray
    t: np.ndarray
    names: list[str]
    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray

    def __len__(self) -> int:
        return int(self.t_ns.shape[0])


@dataclass
class ReferenceSeries:
    """``/redres/reference`` as arrays (N samples).

    Attributes:
        t_ns, t: the time each sample is for [ns], [s].
        rd: (N, 2) r_d [m]; rd_dot: (N, 2) [m/s]; rd_ddot: (N, 2) [m/s²].
        s: (N,) path parameter; sdot: (N,) its rate [1/s].
    """

    t_ns: np.ndarray
    t: np.ndarray
    rd: np.ndarray
    rd_dot: np.ndarray
    rd_ddot: np.ndarray
    s: np.ndarray
    sdot: np.ndarray

    def __len__(self) -> int:
        return int(self.t_ns.shape[0])


@dataclass
class ControllerStateSeries:
    """``/redres/controller_state`` as arrays.

    Attributes:
        t_ns, t: stamps [ns], [s].
        fields: value names (``redres_core.topics.CONTROLLER_STATE_FIELDS`` order).
        values: (N, F) values (bools as 0.0/1.0).
    """

    t_ns: np.ndarray
    t: np.ndarray
    fields: list[str]
    values: np.ndarray

    def __len__(self) -> int:
        return int(self.t_ns.shape[0])

    def column(self, name: str) -> np.ndarray:
        """The (N,) values of field ``name`` (KeyError naming it if absent)."""
        try:
            return self.values[:, self.fields.index(name)]
        except ValueError:
            raise KeyError(f"controller_state has no field {name!r}; has {self.fields}") from None


@dataclass
class DiagnosticRecord:
    """One ``DiagnosticStatus`` of a ``/diagnostics`` message (``t_ns``: header stamp [ns])."""

    t_ns: int
    level: int
    name: str
    message: str
    hardware_id: str
    values: dict[str, str]


@dataclass
class BagData:
    """Decoded content of a redres bag (see :func:`read_bag`).

    Attributes:
        path: the bag directory.
        custom_data: ``custom_data`` of ``metadata.yaml``.
        topics: topic -> ROS type, for every topic in the bag.
        counts: topic -> number of messages.
        start_ns, end_ns: first and last log time [ns] (0, 0 for an empty bag).
        joint_states, torque, controller_state, reference: the step topics as arrays
            (empty arrays if the topic is missing).
        parameter_events: ``(t_ns, node, {name: value})`` per event, ``t_ns`` the event
            stamp [ns], values of ``changed_parameters`` (new/deleted ones are not listed).
        diagnostics: every status of every ``/diagnostics`` message.
        warnings: oddities met while decoding (e.g. array length mismatches -> NaN rows).
    """

    path: Path
    custom_data: dict[str, str]
    topics: dict[str, str]
    counts: dict[str, int]
    start_ns: int
    end_ns: int
    joint_states: JointStateSeries
    torque: JointStateSeries
    reference: ReferenceSeries
    controller_state: ControllerStateSeries
    parameter_events: list[tuple[int, str, dict[str, ParameterValueT]]]
    diagnostics: list[DiagnosticRecord]
    warnings: list[str] = field(default_factory=list)

    def require(self, topics: Iterable[str] = (), custom_data: Iterable[str] = ()) -> None:
        """Raise :class:`BagFormatError` naming the bag and everything missing.

        Args:
            topics: topics that must be present with at least one message.
            custom_data: ``custom_data`` keys that must be present.
        """
        missing_t = [t for t in topics if self.counts.get(t, 0) == 0]
        missing_c = [k for k in custom_data if k not in self.custom_data]
        parts = []
        if missing_t:
            parts.append("missing or empty topics " + ", ".join(missing_t))
        if missing_c:
            parts.append("missing custom_data keys " + ", ".join(missing_c))
        if parts:
            raise BagFormatError(self.path, "; ".join(parts))


def _stamp_ns(stamp: Any) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


# ---- vectorized CDR decoding of fixed-layout messages ---------------------------------
#
# All messages of a redres step topic have the same byte layout (same names, same array
# lengths), so their fields sit at the same offsets.  One message is walked to find the
# offsets ("layout"); all messages of the same length are stacked into an (N, L) byte array;
# those whose length fields and names equal the template's are decoded with numpy views.
# Anything else (other layout, big-endian, malformed) goes through rosbags' decoder.

_U32 = struct.Struct("<I")
_MAX_TEMPLATES = 8  # layouts tried per message length before falling back to rosbags


@dataclass
class _Layout:
    checks: list[tuple[int, int]]  # byte ranges that must equal the template's
    arrays: list[tuple[int, int]]  # (offset, count) of each float64 sequence
    strings: list[list[str]]  # decoded string sequences of the template


def _align(pos: int, n: int) -> int:
    """Align a raw offset (CDR origin after the 4-byte encapsulation header)."""
    return 4 + ((pos - 4 + n - 1) & -n)


def _walk(raw: bytes, steps: Sequence[str]) -> _Layout | None:
    """Offsets of the fields of little-endian CDR ``raw`` laid out as ``steps``."""
    if raw[:2] != b"\x00\x01":
        return None
    lay = _Layout([], [], [])
    pos = 4
    try:
        for step in steps:
            if step in ("time", "duration"):
                pos = _align(pos, 4) + 8
            elif step == "string":
                pos = _align(pos, 4)
                (n,) = _U32.unpack_from(raw, pos)
                lay.checks.append((pos, pos + 4))
                pos += 4 + n
            elif step == "strings":
                pos = _align(pos, 4)
                (count,) = _U32.unpack_from(raw, pos)
                lay.checks.append((pos, pos + 4))
                pos += 4
                names = []
                for _ in range(count):
                    pos = _align(pos, 4)
                    (n,) = _U32.unpack_from(raw, pos)
                    if n < 1 or pos + 4 + n > len(raw):
                        return None
                    lay.checks.append((pos, pos + 4 + n))
                    names.append(raw[pos + 4:pos + 3 + n].decode())
                    pos += 4 + n
                lay.strings.append(names)
            elif step == "one":
                pos = _align(pos, 4)
                (count,) = _U32.unpack_from(raw, pos)
                if count != 1:
                    return None
                lay.checks.append((pos, pos + 4))
                pos += 4
            elif step == "f64s":
                pos = _align(pos, 4)
                (count,) = _U32.unpack_from(raw, pos)
                lay.checks.append((pos, pos + 4))
                pos += 4
                if count:
                    pos = _align(pos, 8)
                lay.arrays.append((pos, count))
                pos += 8 * count
            else:  # pragma: no cover - programming error
                raise AssertionError(step)
    except (struct.error, UnicodeDecodeError):
        return None
    return lay if pos <= len(raw) else None


def _batches(datas: Sequence[bytes], steps: Sequence[str]
             ) -> list[tuple[np.ndarray, _Layout, np.ndarray]]:
    """Groups ``(indices, layout, rows)`` of messages sharing one layout; rows: (k, L) uint8."""
    by_len: dict[int, list[int]] = {}
    for i, d in enumerate(datas):
        by_len.setdefault(len(d), []).append(i)
    out = []
    for length, members in by_len.items():
        idx = np.asarray(members, dtype=np.int64)
        rows = np.frombuffer(b"".join(datas[i] for i in members), dtype=np.uint8)
        rows = rows.reshape(idx.size, length)
        for _ in range(_MAX_TEMPLATES):
            if not idx.size:
                break
            lay = _walk(datas[idx[0]], steps)
            if lay is None:
                idx, rows = idx[1:], rows[1:]
                continue
            ok = np.ones(idx.size, dtype=bool)
            for a, b in [(0, 4), *lay.checks]:
                ok &= (rows[:, a:b] == rows[0, a:b]).all(axis=1)
            out.append((idx[ok], lay, rows[ok]))
            idx, rows = idx[~ok], rows[~ok]
    return out


def _stamps(rows: np.ndarray) -> np.ndarray:
    sec = np.ascontiguousarray(rows[:, 4:8]).view("<i4").reshape(-1).astype(np.int64)
    nsec = np.ascontiguousarray(rows[:, 8:12]).view("<u4").reshape(-1).astype(np.int64)
    return sec * 1_000_000_000 + nsec


def _f64_block(rows: np.ndarray, offset: int, count: int) -> np.ndarray:
    return np.ascontiguousarray(rows[:, offset:offset + 8 * count]).view("<f8")


def _put(out: np.ndarray, sel: np.ndarray | int, values: np.ndarray, bad: list[int]) -> None:
    """Write (k, n) ``values`` to rows ``sel`` of (N, n) ``out`` if n fits, else count bad."""
    n = out.shape[1]
    if values.shape[-1] == n:
        out[sel] = values
    else:
        bad[0] += 1 if np.ndim(sel) == 0 else int(np.size(sel))


_JS_STEPS = ("time", "string", "strings", "f64s", "f64s", "f64s")
_JT_STEPS = ("time", "string", "strings", "one", "f64s", "f64s", "f64s", "f64s", "duration")


def _decode_joint_states(bag: Path, topic: str, datas: list[bytes], store: Any,
                         warnings: list[str]) -> JointStateSeries:
    """``sensor_msgs/JointState`` messages -> :class:`JointStateSeries` (fast path + fallback)."""
    n_msgs = len(datas)
    if not n_msgs:
        e = np.zeros((0, 0))
        return JointStateSeries(np.zeros(0, np.int64), np.zeros(0), [], e, e.copy(), e.copy())
    decode = _decoder(store, T.TOPIC_TYPES[topic])

    def generic(i: int) -> Any:
        try:
            return decode(datas[i])
        except ValueError as err:
            raise BagFormatError(bag, f"{topic}: message {i}: {err}") from err

    names = [str(x) for x in generic(0).name]
    n = len(names)
    t_ns = np.zeros(n_msgs, dtype=np.int64)
    arrays = [np.full((n_msgs, n), np.nan) for _ in range(3)]
    bad = [[0], [0], [0]]
    done = np.zeros(n_msgs, dtype=bool)
    for idx, lay, rows in _batches(datas, _JS_STEPS):
        if lay.strings[0] != names:
            raise BagFormatError(bag, f"{topic}: message {int(idx[0])} has names "
                                      f"{lay.strings[0]}, message 0 has {names}")
        t_ns[idx] = _stamps(rows)
        for k, (off, count) in enumerate(lay.arrays):
            _put(arrays[k], idx, _f64_block(rows, off, count), bad[k])
        done[idx] = True
    for i in np.flatnonzero(~done).tolist():
        m = generic(i)
        if list(m.name) != names:
            raise BagFormatError(bag, f"{topic}: message {i} has names {list(m.name)}, "
                                      f"message 0 has {names}")
        t_ns[i] = _stamp_ns(m.header.stamp)
        for k, a in enumerate((m.position, m.velocity, m.effort)):
            _put(arrays[k], i, np.asarray(a, dtype=np.float64), bad[k])
    for k, what in enumerate(("position", "velocity", "effort")):
        if bad[k][0]:
            warnings.append(f"{topic} {what}: {bad[k][0]} message(s) with an array length "
                            f"other than {n} (NaN rows)")
    return JointStateSeries(t_ns, t_ns * 1e-9, names, *arrays)


def _decode_reference(bag: Path, datas: list[bytes], store: Any,
                      warnings: list[str]) -> ReferenceSeries:
    """``/redres/reference`` JointTrajectory messages -> :class:`ReferenceSeries`."""
    topic = T.REFERENCE
    n_msgs = len(datas)
    t_ns = np.zeros(n_msgs, dtype=np.int64)
    arrays = [np.full((n_msgs, 2), np.nan) for _ in range(4)]  # rd, rd_dot, rd_ddot, [s, sdot]
    bad = [[0], [0], [0], [0]]
    done = np.zeros(n_msgs, dtype=bool)
    for idx, lay, rows in _batches(datas, _JT_STEPS):
        t_ns[idx] = _stamps(rows)
        for k, (off, count) in enumerate(lay.arrays):
            _put(arrays[k], idx, _f64_block(rows, off, count), bad[k])
        done[idx] = True
    if not done.all():
        decode = _decoder(store, T.TOPIC_TYPES[topic])
        for i in np.flatnonzero(~done).tolist():
            try:
                m = decode(datas[i])
            except ValueError as err:
                raise BagFormatError(bag, f"{topic}: message {i}: {err}") from err
            if not m.points:
                raise BagFormatError(bag, f"{topic}: message {i} has no trajectory point")
            p = m.points[0]
            t_ns[i] = _stamp_ns(m.header.stamp)
            for k, a in enumerate((p.positions, p.velocities, p.accelerations, p.effort)):
                _put(arrays[k], i, np.asarray(a, dtype=np.float64), bad[k])
    for k, what in enumerate(("positions", "velocities", "accelerations", "effort [s, sdot]")):
        if bad[k][0]:
            warnings.append(f"{topic} {what}: {bad[k][0]} message(s) with an array length "
                            f"other than 2 (NaN rows)")
    se = arrays[3]
    return ReferenceSeries(t_ns, t_ns * 1e-9, arrays[0], arrays[1], arrays[2],
                           se[:, 0].copy(), se[:, 1].copy())


def _parameter_value_py(v: Any) -> ParameterValueT | list[Any] | None:
    kind = int(v.type)
    if kind == 1:
        return bool(v.bool_value)
    if kind == 2:
        return int(v.integer_value)
    if kind == 3:
        return float(v.double_value)
    if kind == 4:
        return str(v.string_value)
    if kind == 5:
        return [int(x) for x in v.byte_array_value]
    if kind == 6:
        return [bool(x) for x in v.bool_array_value]
    if kind == 7:
        return [int(x) for x in v.integer_array_value]
    if kind == 8:
        return [float(x) for x in v.double_array_value]
    if kind == 9:
        return [str(x) for x in v.string_array_value]
    return None


def _find_mcap(path: Path, info: Mapping[str, Any] | None) -> Path:
    """The MCAP file of bag ``path`` (from metadata, else ``<name>_0.mcap``, else the only one)."""
    if info is not None:
        files = info.get("relative_file_paths") or []
        if isinstance(files, list) and len(files) == 1 and isinstance(files[0], str):
            return path / Path(files[0]).name
        if isinstance(files, list) and len(files) > 1:
            raise BagFormatError(path, f"split bags ({len(files)} files) are not supported")
    default = path / f"{path.name}_0.mcap"
    if default.exists():
        return default
    found = sorted(p for p in path.glob("*.mcap"))
    if len(found) == 1:
        return found[0]
    return default


def _load_metadata(path: Path) -> dict[str, Any]:
    """The ``rosbag2_bagfile_information`` mapping of bag dir ``path`` (BagFormatError if bad)."""
    meta = path / "metadata.yaml"
    if not meta.is_file():
        raise BagFormatError(path, "not a rosbag2 bag (no metadata.yaml)")
    try:
        loaded = yaml.load(meta.read_text(encoding="utf-8"), Loader=_Loader)  # noqa: S506
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as err:
        raise BagFormatError(path, f"unreadable metadata.yaml: {_one_line(err)}") from err
    info = loaded.get("rosbag2_bagfile_information") if isinstance(loaded, dict) else None
    if not isinstance(info, dict):
        raise BagFormatError(path, "metadata.yaml has no rosbag2_bagfile_information mapping")
    return info


def _check_mcap(bag: Path, mcap_path: Path) -> None:
    """Raise a clear BagFormatError unless ``mcap_path`` is an MCAP file with its footer."""
    if not mcap_path.is_file():
        raise BagFormatError(bag, f"MCAP file {mcap_path.name} is missing")
    size = mcap_path.stat().st_size
    with open(mcap_path, "rb") as fh:
        head = fh.read(8)
        if head != MCAP_MAGIC:
            raise BagFormatError(bag, f"{mcap_path.name} is not an MCAP file")
        tail = b""
        if size >= 8 + _FOOTER_LEN + 8:
            fh.seek(size - _FOOTER_LEN - 8)
            tail = fh.read()
    if len(tail) != _FOOTER_LEN + 8 or tail[-8:] != MCAP_MAGIC or tail[0] != 0x02:
        raise BagFormatError(
            bag, f"{mcap_path.name} is incomplete (no MCAP footer: recorder killed?); "
                 f"run 'redres bag repair {bag}'")


@dataclass
class _McapStats:
    message_count: int
    start_ns: int
    end_ns: int
    chunks: int
    counts: dict[str, int]


def _mcap_stats(bag: Path, mcap_path: Path) -> _McapStats:
    """Statistics from the summary of a complete MCAP file (BagFormatError if unreadable)."""
    try:
        with open(mcap_path, "rb") as fh:
            summary = make_reader(fh).get_summary()
    except (OSError, McapError, struct.error, ValueError) as err:
        raise BagFormatError(bag, f"{mcap_path.name}: unreadable MCAP summary: "
                                  f"{_one_line(err)}") from err
    if summary is None or summary.statistics is None:
        raise BagFormatError(bag, f"{mcap_path.name} has no MCAP summary statistics")
    st = summary.statistics
    counts: dict[str, int] = {}
    for cid, ch in summary.channels.items():
        counts[ch.topic] = counts.get(ch.topic, 0) + st.channel_message_counts.get(cid, 0)
    n = int(st.message_count)
    return _McapStats(n, int(st.message_start_time) if n else 0,
                      int(st.message_end_time) if n else 0, len(summary.chunk_indexes), counts)


def _one_line(err: BaseException) -> str:
    text = str(err).strip()
    return text.splitlines()[0] if text else type(err).__name__


def _resolve_bag_dir(path: Path) -> Path:
    if not path.exists():
        raise BagFormatError(path, "does not exist")
    if path.is_file():
        if path.suffix == ".mcap" and (path.parent / "metadata.yaml").is_file():
            return path.parent
        raise BagFormatError(path, "not a bag directory (expected a directory with metadata.yaml)")
    return path


def read_bag(path: Path | str) -> BagData:
    """Read and decode a redres bag (its directory, or the MCAP file inside it).

    Missing topics give empty series; check with :meth:`BagData.require`.

    Raises:
        BagFormatError: not a bag, not MCAP, incomplete (needs :func:`repair_bag`), or
            undecodable; the message names the bag and the problem in one line.
    """
    bag = _resolve_bag_dir(Path(path))
    info = _load_metadata(bag)
    storage = info.get("storage_identifier")
    if storage != "mcap":
        raise BagFormatError(bag, f"storage {storage!r} is not supported (only mcap)")
    mcap_path = _find_mcap(bag, info)
    _check_mcap(bag, mcap_path)
    stats = _mcap_stats(bag, mcap_path)
    if info.get("message_count") != stats.message_count:
        raise BagFormatError(
            bag, f"metadata.yaml lists {info.get('message_count')} messages, "
                 f"{mcap_path.name} holds {stats.message_count} (recorder killed while "
                 f"closing?); run 'redres bag repair {bag}'")
    custom = info.get("custom_data") or {}
    if not isinstance(custom, dict):
        raise BagFormatError(bag, "metadata.yaml custom_data is not a mapping")
    custom_data = {str(k): str(v) for k, v in custom.items()}

    wanted = {T.JOINT_STATES, T.TORQUE, T.REFERENCE, T.CONTROLLER_STATE, T.PARAMETER_EVENTS,
              T.DIAGNOSTICS}
    raw: dict[str, list[tuple[int, bytes]]] = {t: [] for t in wanted}
    try:
        with AnyReader([bag]) as reader:
            topics = {c.topic: c.msgtype for c in reader.connections}
            counts: dict[str, int] = {}
            for c in reader.connections:
                counts[c.topic] = counts.get(c.topic, 0) + c.msgcount
            store = reader.typestore
            conns = [c for c in reader.connections
                     if c.topic in wanted and c.msgtype == T.TOPIC_TYPES[c.topic]]
            odd = [f"{c.topic} ({c.msgtype})" for c in reader.connections
                   if c.topic in wanted and c.msgtype != T.TOPIC_TYPES[c.topic]]
            if odd:
                raise BagFormatError(bag, "unexpected message types: " + ", ".join(odd))
            if conns:
                for conn, t_log, data in reader.messages(connections=conns):
                    raw[conn.topic].append((t_log, data))
            start_ns = int(reader.start_time) if reader.message_count else 0
            end_ns = int(reader.end_time) - 1 if reader.message_count else 0
    except BagFormatError:
        raise
    except (AnyReaderError, OSError, KeyError, ValueError) as err:
        raise BagFormatError(bag, f"cannot read bag: {_one_line(err)}") from err
    except Exception as err:  # rosbags raises assorted errors on corrupt files
        raise BagFormatError(bag, f"cannot read bag: {type(err).__name__}: "
                                  f"{_one_line(err)}") from err

    warnings: list[str] = []
    datas = {topic: [d for _, d in items] for topic, items in raw.items()}

    def generic(topic: str) -> list[Any]:
        if not raw[topic]:
            return []
        dec = _decoder(store, T.TOPIC_TYPES[topic])
        out = []
        for i, (t_log, data) in enumerate(raw[topic]):
            try:
                out.append(dec(data))
            except ValueError as err:
                raise BagFormatError(bag, f"{topic}: message {i} (log time {t_log} ns): "
                                          f"{err}") from err
        return out

    events = [
        (_stamp_ns(m.stamp), str(m.node),
         {str(p.name): _parameter_value_py(p.value) for p in m.changed_parameters})
        for m in generic(T.PARAMETER_EVENTS)
    ]
    diags = [
        DiagnosticRecord(_stamp_ns(m.header.stamp), int(s.level), str(s.name), str(s.message),
                         str(s.hardware_id), {str(kv.key): str(kv.value) for kv in s.values})
        for m in generic(T.DIAGNOSTICS) for s in m.status
    ]
    cs = _decode_joint_states(bag, T.CONTROLLER_STATE, datas[T.CONTROLLER_STATE], store, warnings)
    return BagData(
        path=bag,
        custom_data=custom_data,
        topics=topics,
        counts=counts,
        start_ns=start_ns,
        end_ns=end_ns,
        joint_states=_decode_joint_states(bag, T.JOINT_STATES, datas[T.JOINT_STATES], store,
                                          warnings),
        torque=_decode_joint_states(bag, T.TORQUE, datas[T.TORQUE], store, warnings),
        reference=_decode_reference(bag, datas[T.REFERENCE], store, warnings),
        controller_state=ControllerStateSeries(cs.t_ns, cs.t, cs.names, cs.position),
        parameter_events=events,  # type: ignore[arg-type]
        diagnostics=diags,
        warnings=warnings,
    )


# --------------------------------------------------------------------------------------
# completeness and repair
# --------------------------------------------------------------------------------------


def is_complete(path: Path | str) -> bool:
    """Whether ``path`` is a bag closed cleanly: metadata.yaml valid, the MCAP file has its
    summary and footer, and the message count of metadata.yaml equals the MCAP's."""
    try:
        bag = _resolve_bag_dir(Path(path))
        info = _load_metadata(bag)
        mcap_path = _find_mcap(bag, info)
        _check_mcap(bag, mcap_path)
        return info.get("message_count") == _mcap_stats(bag, mcap_path).message_count
    except (BagError, OSError, McapError, ValueError, TypeError, struct.error):
        return False


@dataclass
class RepairReport:
    """What :func:`repair_bag` did.

    Attributes:
        path: the bag directory.
        already_complete: nothing had to be done (the bag was closed cleanly).
        mcap_path: the (new) MCAP file; original_path: where the original was kept (or None).
        recovered: topic -> messages recovered; message_count: their sum.
        start_ns, end_ns: first and last recovered log time [ns] (0, 0 if none).
        chunks: complete chunks recovered.
        bytes_total: size of the original file [bytes]; bytes_used: bytes up to the end of
            the last complete record; the rest (a partial chunk) is lost.
        stopped: why scanning stopped (e.g. "end of file", "incomplete record at byte N").
        lost_topics: topics named in the old metadata.yaml of which no channel survived.
        skipped_messages: messages of channels whose definition was not recovered.
    """

    path: Path
    already_complete: bool
    mcap_path: Path
    original_path: Path | None
    recovered: dict[str, int]
    message_count: int
    start_ns: int
    end_ns: int
    chunks: int
    bytes_total: int
    bytes_used: int
    stopped: str
    lost_topics: list[str] = field(default_factory=list)
    skipped_messages: int = 0

    @property
    def duration_s(self) -> float:
        """Recovered time span [s]."""
        return (self.end_ns - self.start_ns) * 1e-9

    def __str__(self) -> str:
        if self.already_complete:
            return f"{self.path}: complete, nothing to repair ({self.message_count} messages)"
        per = ", ".join(f"{k}: {v}" for k, v in sorted(self.recovered.items())) or "none"
        lost = self.bytes_total - self.bytes_used
        return (f"{self.path}: recovered {self.message_count} messages in {self.chunks} chunks, "
                f"t = {self.start_ns * 1e-9:.6f} .. {self.end_ns * 1e-9:.6f} s "
                f"({per}); {lost} trailing bytes dropped ({self.stopped}); "
                f"original kept as {self.original_path}")


@dataclass
class _Scan:
    schemas: dict[int, McapSchema] = field(default_factory=dict)
    channels: dict[int, McapChannel] = field(default_factory=dict)
    order: list[tuple[str, int]] = field(default_factory=list)  # ("schema"|"channel", id)
    messages: list[McapMessage] = field(default_factory=list)
    metadata: list[McapMetadata] = field(default_factory=list)
    chunks: int = 0
    used: int = 0
    stopped: str = ""


def _scan_mcap(bag: Path, mcap_path: Path) -> _Scan:
    """Read every complete record of a possibly truncated MCAP file, in file order."""
    scan = _Scan()
    with open(mcap_path, "rb") as fh:
        size = os.fstat(fh.fileno()).st_size
        if size < 8:
            raise BagFormatError(bag, f"{mcap_path.name} is not an MCAP file (too short)")
        buf: bytes | mmap.mmap = mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ)
    try:
        if buf[:8] != MCAP_MAGIC:
            raise BagFormatError(bag, f"{mcap_path.name} is not an MCAP file")
        pos = 8
        scan.used = pos

        def add(record: object) -> None:
            if isinstance(record, McapSchema):
                if record.id not in scan.schemas:
                    scan.order.append(("schema", record.id))
                scan.schemas[record.id] = record
            elif isinstance(record, McapChannel):
                if record.id not in scan.channels:
                    scan.order.append(("channel", record.id))
                scan.channels[record.id] = record
            elif isinstance(record, McapMessage):
                scan.messages.append(record)

        while True:
            if pos == size:
                scan.stopped = "end of file (no footer)"
                break
            if pos + 9 > size:
                scan.stopped = f"incomplete record header at byte {pos}"
                break
            op, length = _BQ.unpack_from(buf, pos)
            end = pos + 9 + length
            if end > size:
                scan.stopped = f"incomplete record (opcode 0x{op:02x}) at byte {pos}"
                break
            body = ReadDataStream(io.BytesIO(buf[pos + 9:end]))
            try:
                if op == 0x01 and pos == 8:
                    header = McapHeader.read(body)
                    if header.profile != "ros2":
                        raise BagFormatError(bag, f"{mcap_path.name}: MCAP profile "
                                                  f"{header.profile!r} is not ros2")
                elif op in (0x03, 0x04):
                    add((McapSchema if op == 0x03 else McapChannel).read(body))
                elif op == 0x05:
                    add(McapMessage.read(body, length))
                elif op == 0x06:
                    chunk = McapChunk.read(body)
                    records = breakup_chunk(chunk, validate_crc=True)
                    for r in records:
                        add(r)
                    scan.chunks += 1
                elif op == 0x0C:
                    scan.metadata.append(McapMetadata.read(body))
                elif op in (0x0F, 0x02):  # data end / footer: the data section is over
                    scan.used = end
                    scan.stopped = "end of data section"
                    break
            except BagFormatError:
                raise
            except (CRCValidationError, McapError, struct.error, ValueError,
                    UnicodeDecodeError, zlib.error) as err:
                scan.stopped = f"corrupt record (opcode 0x{op:02x}) at byte {pos}: {err}"
                break
            pos = end
            scan.used = pos
    finally:
        if isinstance(buf, mmap.mmap):
            buf.close()
    return scan


def _unique(path: Path) -> Path:
    if not path.exists():
        return path
    i = 1
    while path.with_name(f"{path.name}.{i}").exists():
        i += 1
    return path.with_name(f"{path.name}.{i}")


def repair_bag(path: Path | str) -> RepairReport:
    """Make a bag whose recorder was killed readable again, losing nothing recoverable.

    Reads every complete record (complete chunks, CRC-checked) of the MCAP file, stops at
    the first incomplete or corrupt one, writes a new valid MCAP in its place (the original
    is kept as ``<name>.mcap.orig``, the old metadata as ``metadata.yaml.orig``) and a
    ``metadata.yaml`` with the true counts.  A complete bag is left untouched.

    Raises:
        BagFormatError: not a bag directory / no MCAP file / not MCAP.
        BagError: the repaired bag cannot be written.
    """
    bag = Path(path)
    if not bag.is_dir():
        raise BagFormatError(bag, "does not exist" if not bag.exists() else "not a bag directory")
    try:
        info: dict[str, Any] | None = _load_metadata(bag)
    except BagFormatError:
        info = None  # repair can rebuild metadata.yaml from the MCAP file alone
    mcap_path = _find_mcap(bag, info)
    if not mcap_path.is_file():
        raise BagFormatError(bag, f"no MCAP file ({mcap_path.name}) to repair")

    if info is not None and is_complete(bag):
        st = _mcap_stats(bag, mcap_path)
        size = mcap_path.stat().st_size
        return RepairReport(bag, True, mcap_path, None, st.counts, st.message_count,
                            st.start_ns, st.end_ns, st.chunks, size, size, "complete")

    bytes_total = mcap_path.stat().st_size
    scan = _scan_mcap(bag, mcap_path)

    custom: dict[str, str] = {}
    for md in scan.metadata:
        if md.name == MCAP_METADATA_NAME:
            custom = dict(md.metadata)
    if info is not None and isinstance(info.get("custom_data"), dict):
        custom = {str(k): str(v) for k, v in info["custom_data"].items()}

    tmp = mcap_path.with_name(mcap_path.name + ".repair-tmp")
    topics: dict[int, _TopicInfo] = {}
    new_cid: dict[int, int] = {}
    skipped = 0
    start_ns: int | None = None
    end_ns: int | None = None
    try:
        with open(tmp, "wb") as fh:
            writer = McapWriter(fh, chunk_size=1024 * 1024, compression=CompressionType.NONE,
                                index_types=IndexType.ALL, enable_crcs=True)
            writer.start(profile="ros2", library=LIBRARY)
            writer.add_metadata(MCAP_METADATA_NAME, custom)
            new_sid: dict[int, int] = {}
            for kind, old in scan.order:
                if kind == "schema":
                    s = scan.schemas[old]
                    new_sid[old] = writer.register_schema(s.name, s.encoding, s.data)
                else:
                    c = scan.channels[old]
                    if c.schema_id not in new_sid:
                        continue
                    new_cid[old] = writer.register_channel(c.topic, c.message_encoding,
                                                           new_sid[c.schema_id], dict(c.metadata))
                    msgtype = scan.schemas[c.schema_id].name
                    topics[old] = _TopicInfo(
                        c.topic, msgtype, c.metadata.get("offered_qos_profiles", ""),
                        c.metadata.get("topic_type_hash", ""))
            for m in scan.messages:
                cid = new_cid.get(m.channel_id)
                if cid is None:
                    skipped += 1
                    continue
                writer.add_message(cid, m.log_time, m.data, m.publish_time, m.sequence)
                topics[m.channel_id].count += 1
                start_ns = m.log_time if start_ns is None else min(start_ns, m.log_time)
                end_ns = m.log_time if end_ns is None else max(end_ns, m.log_time)
            meta = _bag_metadata(mcap_name=mcap_path.name, topics=topics.values(),
                                 start_ns=start_ns, end_ns=end_ns, custom_data=custom)
            writer.add_metadata("rosbag2", {"serialized_metadata": _dump_yaml(meta).strip()})
            writer.finish()
            fh.flush()
            os.fsync(fh.fileno())
    except (OSError, McapError) as err:
        raise BagError(f"{bag}: cannot write repaired MCAP file {tmp.name}: {err}") from err

    try:
        original = _unique(mcap_path.with_name(mcap_path.name + ".orig"))
        os.replace(mcap_path, original)
        os.replace(tmp, mcap_path)
        meta_path = bag / "metadata.yaml"
        if meta_path.exists():
            os.replace(meta_path, _unique(meta_path.with_name("metadata.yaml.orig")))
        _write_text_atomic(meta_path, _metadata_yaml(meta))
    except OSError as err:
        raise BagError(f"{bag}: cannot install repaired bag: {err}") from err

    recovered: dict[str, int] = {}
    for t in topics.values():
        recovered[t.name] = recovered.get(t.name, 0) + t.count
    old_topics = []
    if info is not None:
        for entry in info.get("topics_with_message_count") or []:
            try:
                old_topics.append(str(entry["topic_metadata"]["name"]))
            except (KeyError, TypeError):
                continue
    return RepairReport(
        path=bag, already_complete=False, mcap_path=mcap_path, original_path=original,
        recovered=recovered, message_count=sum(recovered.values()),
        start_ns=start_ns or 0, end_ns=end_ns or 0, chunks=scan.chunks,
        bytes_total=bytes_total, bytes_used=scan.used, stopped=scan.stopped,
        lost_topics=[t for t in old_topics if t not in recovered], skipped_messages=skipped,
    )
