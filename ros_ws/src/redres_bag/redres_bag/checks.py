"""Is a bag complete? The MCAP footer, the summary statistics and the message count of
``metadata.yaml``: the checks :func:`redres_bag.reader.read_bag`, ``redres bag info`` and
:func:`redres_bag.repair.repair_bag` share.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mcap.exceptions import McapError
from mcap.reader import make_reader

from redres_bag.errors import BagError, BagFormatError
from redres_bag.metadata import MCAP_MAGIC, find_mcap, load_metadata, one_line
from redres_bag.paths import resolve_bag_dir

_FOOTER_LEN = 1 + 8 + 20  # opcode, length, summary_start, summary_offset_start, crc



def check_mcap(bag: Path, mcap_path: Path) -> None:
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
class McapStats:
    message_count: int
    start_ns: int
    end_ns: int
    chunks: int
    counts: dict[str, int]


def mcap_stats(bag: Path, mcap_path: Path) -> McapStats:
    """Statistics from the summary of a complete MCAP file (BagFormatError if unreadable)."""
    try:
        with open(mcap_path, "rb") as fh:
            summary = make_reader(fh).get_summary()
    except (OSError, McapError, struct.error, ValueError) as err:
        raise BagFormatError(bag, f"{mcap_path.name}: unreadable MCAP summary: "
                                  f"{one_line(err)}") from err
    if summary is None or summary.statistics is None:
        raise BagFormatError(bag, f"{mcap_path.name} has no MCAP summary statistics")
    st = summary.statistics
    counts: dict[str, int] = {}
    for cid, ch in summary.channels.items():
        counts[ch.topic] = counts.get(ch.topic, 0) + st.channel_message_counts.get(cid, 0)
    n = int(st.message_count)
    return McapStats(n, int(st.message_start_time) if n else 0,
                      int(st.message_end_time) if n else 0, len(summary.chunk_indexes), counts)


def is_complete(path: Path | str) -> bool:
    """Whether ``path`` is a bag closed cleanly: metadata.yaml valid, the MCAP file has its
    summary and footer, and the message count of metadata.yaml equals the MCAP's."""
    try:
        bag = resolve_bag_dir(Path(path))
        info = load_metadata(bag)
        mcap_path = find_mcap(bag, info)
        check_mcap(bag, mcap_path)
        return info.get("message_count") == mcap_stats(bag, mcap_path).message_count
    except (BagError, OSError, McapError, ValueError, TypeError, struct.error):
        return False


def check_complete(bag: Path) -> None:
    """Raise :class:`BagFormatError` saying why ``bag`` is not a complete MCAP bag;
    ``redres bag repair`` is advised only where it can help (it rebuilds a bag from the
    records of an MCAP file: a missing footer or summary, a wrong or unreadable
    metadata.yaml), never for another storage or a file that is not MCAP.
    """
    repair = f"run 'redres bag repair {bag}'"
    not_repairable = "not a bag 'redres bag repair' can fix"
    try:
        info: dict[str, Any] | None = load_metadata(bag)
        meta_problem = ""
    except BagFormatError as err:
        info, meta_problem = None, err.problem
    storage = None if info is None else info.get("storage_identifier")
    if storage is not None and storage != "mcap":
        raise BagFormatError(bag, f"storage {storage!r}: redres reads MCAP bags only "
                                  f"({not_repairable})")
    mcap_path = find_mcap(bag, info)
    if not mcap_path.is_file():
        raise BagFormatError(bag, f"no MCAP file {mcap_path.name} ({not_repairable})")
    try:
        with open(mcap_path, "rb") as fh:
            head = fh.read(len(MCAP_MAGIC))
    except OSError as err:
        raise BagFormatError(bag, f"cannot read {mcap_path.name}: "
                                  f"{err.strerror or err}") from err
    if head != MCAP_MAGIC:
        raise BagFormatError(bag, f"{mcap_path.name} is not an MCAP file ({not_repairable})")
    if info is None:
        raise BagFormatError(bag, f"{meta_problem}; {repair} to rebuild it from "
                                  f"{mcap_path.name}")
    check_mcap(bag, mcap_path)  # no footer: says "run 'redres bag repair'"
    try:
        stats = mcap_stats(bag, mcap_path)
    except BagFormatError as err:
        raise BagFormatError(bag, f"{err.problem}; {repair}") from err
    if info.get("message_count") != stats.message_count:
        raise BagFormatError(bag, f"metadata.yaml says {info.get('message_count')} "
                                  f"messages, {mcap_path.name} holds "
                                  f"{stats.message_count}; {repair}")
