"""``redres bag repair BAG`` and ``redres bag info BAG``: thin shells around :mod:`redres_bag`.

``repair`` runs :func:`redres_bag.repair_bag` (a bag whose recorder was killed: every
complete chunk is kept, the chunk in progress is lost, the original MCAP file and
metadata.yaml are kept next to the new ones as ``*.orig``) and prints its
:class:`~redres_bag.RepairReport`; exit 0, also for a bag that was complete already.

``info`` prints a complete bag's message counts per topic, its time span and the keys of
its ``custom_data``; any other path is an error (exit 2) that says what is wrong and names
``redres bag repair`` only when repair can fix it (an MCAP file without its footer or with
a wrong metadata.yaml), never for a file that is not MCAP
(:func:`redres_bag.check_complete`).

Exit codes: 0 done, 2 not a bag / not repairable / incomplete (``info``).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from redres_core.errors import ExitCode


def cmd_repair(args: argparse.Namespace) -> int:
    """``redres bag repair BAG``."""
    from redres_bag import repair_bag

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


def bag_info(path: Path) -> dict[str, Any]:
    """Counts, types, time span and custom_data keys of a complete bag.

    Raises:
        BagFormatError: not a bag, or incomplete (names ``redres bag repair``).
    """
    from rosbags.highlevel import AnyReader

    from redres_bag import BagFormatError, bag_dir, check_complete, load_metadata

    bag = bag_dir(path)
    if not bag.exists():
        raise BagFormatError(bag, "does not exist")
    if not bag.is_dir() or not ((bag / "metadata.yaml").is_file() or any(bag.glob("*.mcap"))):
        raise BagFormatError(bag, "not a bag directory (no metadata.yaml)")
    check_complete(bag)   # an MCAP file without metadata.yaml: repair rebuilds it
    custom = load_metadata(bag).get("custom_data") or {}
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
