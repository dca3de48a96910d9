"""The crash-tolerant bag writer (rosbag2 v9 directory, one MCAP file).

Writing uses :class:`mcap.writer.Writer` directly (not rosbags' writer) so that chunks are
small, are closed and the file flushed on a size *or* time budget, and a preliminary
``metadata.yaml`` exists from the start: a recorder killed with SIGKILL loses at most the
chunk in progress, and :func:`redres_bag.repair.repair_bag` turns what is left into a valid
bag. ``AnyReader`` matches the connections of ``metadata.yaml`` with the MCAP channels by
topic, type *and* QoS profiles and checks the RIHS01 type hash: both are written from the
same values here.
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Mapping
from pathlib import Path
from types import TracebackType
from typing import Any, Literal

import yaml
from mcap.exceptions import McapError
from mcap.writer import CompressionType, IndexType
from mcap.writer import Writer as McapWriter

from redres_bag.cdr import typestore
from redres_bag.errors import BagExistsError, BagWriteError
from redres_bag.metadata import (
    LIBRARY,
    MCAP_METADATA_NAME,
    REDRES_QOS_PROFILES,
    TopicInfo,
    bag_metadata,
    check_custom_data,
    dump_yaml,
    metadata_yaml,
    parse_qos,
    write_text_atomic,
)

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
        self.custom_data: dict[str, str] = check_custom_data(custom_data)
        self.chunk_size = int(chunk_size)
        self.flush_interval_s = flush_interval_s
        self.fsync = fsync
        self._ts = typestore()
        self._lock = threading.Lock()
        self._topics: dict[str, TopicInfo] = {}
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
                parse_qos(qos_profiles)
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
                self._topics[topic] = TopicInfo(topic, msgtype, qos_profiles, type_hash)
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
        checked = check_custom_data(updates)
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
        return bag_metadata(mcap_name=self.mcap_path.name, topics=self._topics.values(),
                             start_ns=self._start_ns, end_ns=self._end_ns,
                             custom_data=self.custom_data)

    def _write_metadata_yaml(self) -> None:
        write_text_atomic(self.metadata_path, metadata_yaml(self._info()))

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
                    "rosbag2", {"serialized_metadata": dump_yaml(info).strip()})
                self._writer.finish()
                self._file.flush()
                os.fsync(self._file.fileno())
            except (OSError, McapError) as err:
                raise BagWriteError(f"{self.path}: cannot finish MCAP file: {err}") from err
            finally:
                self._file.close()
            try:
                write_text_atomic(self.metadata_path, metadata_yaml(info))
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
