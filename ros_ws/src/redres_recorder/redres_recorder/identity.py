"""Publisher identity: whether a message's publisher (its GID) is one of the launch's nodes.

With a members file (``--members-file``: JSON ``{"nodes": {node name: pid}}``, written by
the launcher once it has started the nodes), a message is recorded only if its publisher
is one of the launch's nodes *in* one of the launch's processes:

* the process: in a Fast DDS GUID, prefix bytes 4-5 are the low 16 bits of the writing
  process's pid, little endian (Fast DDS ``GuidUtils``: bytes 0-1 vendor ``01 0f``, 2-3
  host id, 6-7 random per process); they must be a member's (and bytes 2-3 the
  recorder's own host id), :func:`gid_pid16`;
* the node: the graph's name of that endpoint GID (``Node.get_publishers_info_by_topic``)
  must be that member's name.

A hand-started ``redres_traj`` has the right name in another process; another launch's
nodes live in other processes. A publisher that the graph has not named yet is held back (in
memory, in order) until it is, at most :data:`PENDING_MAX_S` (then its process decides).
Messages from anybody else are dropped and counted per topic and per publisher
(:class:`PublisherGate`; which drops count is the recorder's business,
:mod:`redres_recorder.recorder_node`). Without a members file every publisher is accepted.

Kept apart from the recorder node because it is one decision with its own state (members,
verdicts, held-back messages, foreign publishers) that only needs the node for graph
look-ups.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from redres_core import topics as T

#: longest a publisher of a launch process is held back waiting for the graph to name its
#: node [s]; then the process alone decides.
PENDING_MAX_S = 5.0
#: how often held-back publishers are looked up again [s].
RETRY_PERIOD_S = 0.05
#: RTPS vendor id of eProsima Fast DDS (the first two bytes of its GUIDs).
FASTDDS_VENDOR = b"\x01\x0f"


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


class PublisherGate:
    """Decides, once per publisher GID, whether its messages are the launch's; holds back
    the messages of publishers not decidable yet; counts the dropped ones.

    Args:
        members_file: the launch's ``{"nodes": {name: pid}}`` (may appear later); None:
            accept every publisher.
        node_name: the recorder node's name (its own endpoints give this host's id).

    :attr:`node` (the recorder's rclpy node, for graph look-ups) and :attr:`own_topic` (a
    topic the recorder subscribes to) are set by the recorder once they exist.
    """

    def __init__(self, members_file: Path | None, node_name: str) -> None:
        self.members_file = members_file
        self.node_name = node_name
        self.node: Any = None
        self.own_topic: str | None = None
        #: dropped messages of publishers outside the launch, per topic
        self.foreign: dict[str, int] = {}
        self._foreign_gids: dict[bytes, list[Any]] = {}   # GID -> [topic, count, name]
        self.pending: list[tuple[str, bytes, bytes]] = []   # publishers not decided yet
        self._pending_since: dict[bytes, float] = {}
        self._verdict: dict[bytes, bool] = {}                 # GID -> accepted?
        self._members: dict[str, int] | None = None
        self._host: bytes | None = None
        self._host_known = False

    @property
    def undecided(self) -> bool:
        """Whether some publisher's messages are held back, not decided yet."""
        return bool(self._pending_since)

    def admit(self, topic: str, data: bytes, gid: bytes, now: float) -> bool | None:
        """Whether the message ``data`` of publisher ``gid`` is the launch's; None: held back
        (in :attr:`pending`, received at ``now`` [s, monotonic]) until
        :meth:`resolve_pending` decides."""
        ok = self._verdict.get(gid)
        if ok is None:
            if gid not in self._pending_since:
                ok = self.decide(topic, gid, force=False)
            if ok is None:
                self._pending_since.setdefault(gid, now)
                self.pending.append((topic, data, gid))
                return None
            self._verdict[gid] = ok
        return ok

    def count_foreign(self, topic: str, gid: bytes) -> None:
        """Count one dropped message of publisher ``gid`` on ``topic``."""
        self.foreign[topic] = self.foreign.get(topic, 0) + 1
        entry = self._foreign_gids.get(gid)
        if entry is None:
            self._foreign_gids[gid] = [topic, 1, self.graph_name(topic, gid)]
        else:
            entry[1] += 1

    @property
    def foreign_total(self) -> int:
        """Messages dropped because their publisher is outside the launch."""
        return sum(self.foreign.values())

    # -- look-ups ---------------------------------------------------------------------------
    def graph_name(self, topic: str, gid: bytes) -> str | None:
        """The graph's node name of the publisher ``gid`` on ``topic`` (None: not known)."""
        for info in self.node.get_publishers_info_by_topic(topic):
            if bytes(info.endpoint_gid)[:16] == gid[:16]:
                name, ns = info.node_name, info.node_namespace
                if not name or name.startswith("_NODE_NAME_UNKNOWN"):
                    return None
                return name if ns in ("/", "") else f"{ns.rstrip('/')}/{name}"
        return None

    def own_host(self) -> bytes | None:
        """Host id bytes of this process's GUIDs (from the recorder's own endpoints)."""
        if not self._host_known and self.own_topic is not None:
            for info in self.node.get_subscriptions_info_by_topic(self.own_topic):
                gid = bytes(info.endpoint_gid)
                if info.node_name == self.node_name and gid_pid16(gid) is not None:
                    self._host, self._host_known = gid[2:4], True
                    break
        return self._host

    def decide(self, topic: str, gid: bytes, force: bool) -> bool | None:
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
        host = self.own_host() if pid16 is not None else None
        if host is not None and gid[2:4] != host:
            return False
        name = self.graph_name(topic, gid)
        if name is None:
            # the process is one of the launch's (Fast DDS); the graph has not named the node
            return (pid16 is not None) if force else None
        return name in names

    def name_foreign(self) -> None:
        """Look up the node names of foreign publishers the graph had not named yet."""
        for gid, entry in self._foreign_gids.items():
            if entry[2] is None and self.node is not None:
                entry[2] = self.graph_name(entry[0], gid)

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

    def resolve_pending(self, force: bool, record: Callable[[str, bytes], None],
                        drop: Callable[[str, bytes, bytes], None]) -> None:
        """Decide the held-back publishers that are decidable now (all if ``force``; those
        held :data:`PENDING_MAX_S` by their process alone) and hand their messages, in
        order, to ``record(topic, data)`` or ``drop(topic, data, gid)``."""
        now = time.monotonic()
        decided: dict[bytes, bool] = {}
        first_topic: dict[bytes, str] = {}
        for topic, _data, gid in self.pending:
            first_topic.setdefault(gid, topic)
        for gid, since in list(self._pending_since.items()):
            ok = self.decide(first_topic.get(gid, T.CLOCK), gid,
                             force=force or now - since >= PENDING_MAX_S)
            if ok is not None:
                decided[gid] = self._verdict[gid] = ok
                del self._pending_since[gid]
        if not decided:
            return
        keep = []
        for topic, data, gid in self.pending:
            ok = decided.get(gid)
            if ok is None:
                keep.append((topic, data, gid))
            elif ok:
                record(topic, data)
            else:
                drop(topic, data, gid)
        self.pending = keep
