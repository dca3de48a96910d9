"""Repair of a bag whose recorder was killed: every complete record kept, a valid bag
written in its place, the originals kept as ``*.orig``.
"""

from __future__ import annotations

import io
import mmap
import os
import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.records import Channel as McapChannel
from mcap.records import Chunk as McapChunk
from mcap.records import Header as McapHeader
from mcap.records import Message as McapMessage
from mcap.records import Metadata as McapMetadata
from mcap.records import Schema as McapSchema
from mcap.stream_reader import CRCValidationError, breakup_chunk
from mcap.writer import CompressionType, IndexType
from mcap.writer import Writer as McapWriter

from redres_bag.checks import is_complete, mcap_stats
from redres_bag.errors import BagError, BagFormatError
from redres_bag.metadata import (
    LIBRARY,
    MCAP_MAGIC,
    MCAP_METADATA_NAME,
    TopicInfo,
    bag_metadata,
    dump_yaml,
    find_mcap,
    load_metadata,
    metadata_yaml,
    write_text_atomic,
)

_BQ = struct.Struct("<BQ")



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
        info: dict[str, Any] | None = load_metadata(bag)
    except BagFormatError:
        info = None  # repair can rebuild metadata.yaml from the MCAP file alone
    mcap_path = find_mcap(bag, info)
    if not mcap_path.is_file():
        raise BagFormatError(bag, f"no MCAP file ({mcap_path.name}) to repair")

    if info is not None and is_complete(bag):
        st = mcap_stats(bag, mcap_path)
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
    topics: dict[int, TopicInfo] = {}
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
                    topics[old] = TopicInfo(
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
            meta = bag_metadata(mcap_name=mcap_path.name, topics=topics.values(),
                                 start_ns=start_ns, end_ns=end_ns, custom_data=custom)
            writer.add_metadata("rosbag2", {"serialized_metadata": dump_yaml(meta).strip()})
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
        write_text_atomic(meta_path, metadata_yaml(meta))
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
