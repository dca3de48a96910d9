"""``redres bag repair BAG`` and ``redres bag info BAG``: thin shells around :mod:`bagio`.

``repair`` runs :func:`redres_bag.bagio.repair_bag` (a bag whose recorder was killed: every
complete chunk is kept, the chunk in progress is lost, the original MCAP file and
metadata.yaml are kept next to the new ones as ``*.orig``) and prints its
:class:`~redres_bag.bagio.RepairReport`; exit 0, also for a bag that was complete already.

``info`` prints a complete bag's message counts per topic, its time span and the keys of
its ``custom_data``; any other path is an error (exit 2) that says what is wrong and names
``redres bag repair`` only when repair can fix it (an MCAP file without its footer or with
a wrong metadata.yaml), never for a file that is not MCAP.

Exit codes: 0 done, 2 not a bag / not repairable / incomplete (``info``).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from redres_core.errors import ExitCode

from redres_cli.cli import register


def cmd_repair(args: argparse.Namespace) -> int:
    """``redres bag repair BAG``."""
    from redres_bag.bagio import repair_bag

    report = repair_bag(Path(args.bag))
    if args.json:
        print(json.dumps({
            "bag": str(report.path), "already_complete": report.already_complete,
            "recovered": report.recovered, "message_count": report.message_count,
            "start_ns": report.start_ns, "end_ns": report.end_ns,
            "duration_s": report.duration_s, "chunks": report.chunks,
            "bytes_total": report.bytes_total, "bytes_used": report.bytes_used,
            "stopped": report.stopped, "lost_topics": report.lost_topics,
            "skipped_messages": report.skipped_messages,
            "original": None if report.original_path is None else str(report.original_path),
        }))
    else:
        print(f"redres bag repair: {report}")
    return ExitCode.OK


def check_complete(bag: Path) -> None:
    """Raise :class:`~redres_bag.bagio.BagFormatError` saying why ``bag`` is not a complete
    MCAP bag; ``redres bag repair`` is advised only where it can help (it rebuilds a bag
    from the records of an MCAP file: a missing footer or summary, a wrong or unreadable
    metadata.yaml), never for another storage or a file that is not MCAP.
    """
    from redres_bag import bagio
    from redres_bag.bagio import BagFormatError

    repair = f"run 'redres bag repair {bag}'"
    not_repairable = "not a bag 'redres bag repair' can fix"
    try:
        info: dict[str, Any] | None = bagio._load_metadata(bag)
        meta_problem = ""
    except BagFormatError as err:
        info, meta_problem = None, err.problem
    storage = None if info is None else info.get("storage_identifier")
    if storage is not None and storage != "mcap":
        raise BagFormatError(bag, f"storage {storage!r}: redres reads MCAP bags only "
                                  f"({not_repairable})")
    mcap_path = bagio._find_mcap(bag, info)
    if not mcap_path.is_file():
        raise BagFormatError(bag, f"no MCAP file {mcap_path.name} ({not_repairable})")
    try:
        with open(mcap_path, "rb") as fh:
            head = fh.read(len(bagio.MCAP_MAGIC))
    except OSError as err:
        raise BagFormatError(bag, f"cannot read {mcap_path.name}: "
                                  f"{err.strerror or err}") from err
    if head != bagio.MCAP_MAGIC:
        raise BagFormatError(bag, f"{mcap_path.name} is not an MCAP file ({not_repairable})")
    if info is None:
        raise BagFormatError(bag, f"{meta_problem}; {repair} to rebuild it from "
                                  f"{mcap_path.name}")
    bagio._check_mcap(bag, mcap_path)  # no footer: says "run 'redres bag repair'"
    try:
        stats = bagio._mcap_stats(bag, mcap_path)
    except BagFormatError as err:
        raise BagFormatError(bag, f"{err.problem}; {repair}") from err
    if info.get("message_count") != stats.message_count:
        raise BagFormatError(bag, f"metadata.yaml says {info.get('message_count')} "
                                  f"messages, {mcap_path.name} holds "
                                  f"{stats.message_count}; {repair}")


def bag_info(path: Path) -> dict[str, Any]:
    """Counts, types, time span and custom_data keys of a complete bag.

    Raises:
        BagFormatError: not a bag, or incomplete (names ``redres bag repair``).
    """
    import yaml
    from rosbags.highlevel import AnyReader

    from redres_bag.bagio import BagFormatError

    bag = Path(path)
    if bag.is_file() and bag.suffix == ".mcap":
        bag = bag.parent
    if not bag.exists():
        raise BagFormatError(bag, "does not exist")
    if not bag.is_dir() or not ((bag / "metadata.yaml").is_file() or any(bag.glob("*.mcap"))):
        raise BagFormatError(bag, "not a bag directory (no metadata.yaml)")
    check_complete(bag)   # an MCAP file without metadata.yaml: repair rebuilds it
    meta = yaml.safe_load((bag / "metadata.yaml").read_text(encoding="utf-8")) or {}
    info = meta.get("rosbag2_bagfile_information", {}) if isinstance(meta, dict) else {}
    custom = info.get("custom_data") or {}
    topics: dict[str, dict[str, Any]] = {}
    try:
        with AnyReader([bag]) as reader:
            for c in reader.connections:
                entry = topics.setdefault(c.topic, {"type": c.msgtype, "count": 0})
                entry["count"] += c.msgcount
            n = reader.message_count
            start = int(reader.start_time) if n else 0
            end = int(reader.end_time) - 1 if n else 0
    except Exception as err:  # rosbags raises assorted errors on odd files
        raise BagFormatError(bag, f"cannot read bag: {type(err).__name__}: {err}") from err
    return {"bag": str(bag), "complete": True, "message_count": n,
            "start_ns": start, "end_ns": end, "duration_s": (end - start) * 1e-9,
            "topics": topics, "custom_data_keys": sorted(str(k) for k in custom),
            "scenario": str(custom.get("redres.scenario", "")),
            "source": str(custom.get("redres.source", ""))}


def cmd_info(args: argparse.Namespace) -> int:
    """``redres bag info BAG``."""
    info = bag_info(Path(args.bag))
    if args.json:
        print(json.dumps(info))
        return ExitCode.OK
    out = sys.stdout
    print(f"bag: {info['bag']}", file=out)
    print(f"complete: yes; {info['message_count']} messages", file=out)
    print(f"duration: {info['duration_s']:.6f} s (t = {info['start_ns'] * 1e-9:.6f} .. "
          f"{info['end_ns'] * 1e-9:.6f} s)", file=out)
    print("topics:", file=out)
    width = max((len(t) for t in info["topics"]), default=0)
    for topic, entry in sorted(info["topics"].items()):
        print(f"  {topic:<{width}}  {entry['count']:>8}  {entry['type']}", file=out)
    print(f"custom_data: {', '.join(info['custom_data_keys']) or '(none)'}", file=out)
    if info["scenario"] or info["source"]:
        print(f"scenario: {info['scenario']} (source {info['source']})", file=out)
    return ExitCode.OK


@register
def add(sub: Any) -> None:
    """Add ``redres bag repair`` and ``redres bag info``."""
    p = sub.add_parser("bag", help="inspect or repair a bag",
                       description="Bag utilities: 'repair' a bag whose recorder was killed, "
                       "'info' on a bag.")
    verbs = p.add_subparsers(dest="verb", required=True, metavar="VERB")
    r = verbs.add_parser("repair", help="make a bag whose recorder was killed readable",
                         description="Recover every complete chunk of a bag whose recorder "
                         "was killed into a valid bag with a correct metadata.yaml (the "
                         "chunk in progress is lost; the originals are kept as *.orig).")
    r.add_argument("bag", metavar="BAG", help="bag directory")
    r.add_argument("--json", action="store_true", help="print one JSON object")
    r.set_defaults(func=cmd_repair)
    i = verbs.add_parser("info", help="message counts, duration, custom_data keys",
                         description="Print a complete bag's message counts per topic, time "
                         "span and custom_data keys.")
    i.add_argument("bag", metavar="BAG", help="bag directory")
    i.add_argument("--json", action="store_true", help="print one JSON object")
    i.set_defaults(func=cmd_info)
