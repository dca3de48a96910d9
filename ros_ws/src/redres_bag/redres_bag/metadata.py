"""rosbag2 ``metadata.yaml`` (version 9) of a one-file MCAP bag: QoS profiles, the
``rosbag2_bagfile_information`` mapping, ``custom_data``, and locating a bag's MCAP file.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import yaml

from redres_bag.errors import BagFormatError, BagWriteError

MCAP_MAGIC = b"\x89MCAP0\r\n"
ROS_DISTRO = "jazzy"
METADATA_VERSION = 9
#: name of the MCAP metadata record carrying ``custom_data``.
MCAP_METADATA_NAME = "redres"
LIBRARY = "redres"
_INFINITE = {"sec": 9223372036, "nsec": 854775807}  # rmw's "infinite" duration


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


def dump_yaml(data: object) -> str:
    return yaml.dump(data, Dumper=_Dumper, sort_keys=False, default_flow_style=False,
                     allow_unicode=True, width=1_000_000)


def write_text_atomic(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` via a temporary file and rename (never half a file)."""
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", encoding="utf-8") as fh:
        fh.write(text)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def parse_qos(profiles: str) -> list[dict[str, Any]]:
    """The QoS YAML string as the list written to ``metadata.yaml`` ([] for "")."""
    if not profiles.strip():
        return []
    loaded = yaml.load(profiles, Loader=_Loader)  # noqa: S506 (a safe loader)
    if not isinstance(loaded, list) or not all(isinstance(x, dict) for x in loaded):
        raise ValueError("offered_qos_profiles must be a YAML list of mappings")
    return loaded


@dataclass
class TopicInfo:
    name: str
    msgtype: str
    qos: str
    type_hash: str
    count: int = 0


def bag_metadata(
    *,
    mcap_name: str,
    topics: Iterable[TopicInfo],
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
                    "offered_qos_profiles": parse_qos(t.qos),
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


def metadata_yaml(info: Mapping[str, Any]) -> str:
    return dump_yaml({"rosbag2_bagfile_information": dict(info)})


def check_custom_data(custom_data: Mapping[str, str]) -> dict[str, str]:
    bad = [k for k, v in custom_data.items() if not isinstance(k, str) or not isinstance(v, str)]
    if bad:
        raise BagWriteError(f"custom_data keys and values must be str; not so for {bad!r}")
    return dict(custom_data)


def find_mcap(path: Path, info: Mapping[str, Any] | None) -> Path:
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


def load_metadata(path: Path) -> dict[str, Any]:
    """The ``rosbag2_bagfile_information`` mapping of bag dir ``path`` (BagFormatError if bad)."""
    meta = path / "metadata.yaml"
    if not meta.is_file():
        raise BagFormatError(path, "not a rosbag2 bag (no metadata.yaml)")
    try:
        loaded = yaml.load(meta.read_text(encoding="utf-8"), Loader=_Loader)  # noqa: S506
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as err:
        raise BagFormatError(path, f"unreadable metadata.yaml: {one_line(err)}") from err
    info = loaded.get("rosbag2_bagfile_information") if isinstance(loaded, dict) else None
    if not isinstance(info, dict):
        raise BagFormatError(path, "metadata.yaml has no rosbag2_bagfile_information mapping")
    return info


def one_line(err: BaseException) -> str:
    text = str(err).strip()
    return text.splitlines()[0] if text else type(err).__name__
