"""ROS_DOMAIN_ID leases: one lock file per domain under ``/tmp/redres-domains``.

A lease is an exclusive ``flock`` on ``<dir>/<id>.lock``, held for as long as the file
stays open, so it vanishes with its holder (no stale locks after a crash). Child processes
may inherit the descriptor (``pass_fds``) to keep the lease until the last of them exits.
``redres launch`` (when ROS_DOMAIN_ID is not set) and the test helpers take leases from the
same directory, so parallel runs never share a domain.
"""

from __future__ import annotations

import fcntl
import itertools
import os
from pathlib import Path

from redres_tools.errors import RedresToolsError

LOCK_DIR = Path(os.environ.get("REDRES_DOMAIN_LOCK_DIR", "/tmp/redres-domains"))
#: domains handed out (0 is the ROS default, left to the user; <= 101 keeps Fast DDS's
#: default ports valid on Linux).
DOMAIN_RANGE = range(1, 101)
_counter = itertools.count()


class DomainLease:
    """An exclusive lease on one ROS_DOMAIN_ID (context manager; :meth:`release`)."""

    def __init__(self, domain_id: int, fd: int, path: Path) -> None:
        self.domain_id = domain_id
        self.fd = fd
        self.path = path

    def release(self) -> None:
        """Give the domain back (idempotent)."""
        if self.fd >= 0:
            try:
                os.close(self.fd)
            finally:
                self.fd = -1

    def __enter__(self) -> DomainLease:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()

    def __repr__(self) -> str:
        return f"DomainLease({self.domain_id})"


def try_lease(domain_id: int, lock_dir: Path | None = None) -> DomainLease | None:
    """Lease ``domain_id`` if no other process holds it, else None."""
    folder = Path(lock_dir or LOCK_DIR)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        try:
            os.chmod(folder, 0o1777)
        except OSError:
            pass
        path = folder / f"{domain_id}.lock"
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o666)
    except OSError as err:
        raise RedresToolsError(f"cannot use domain lock folder '{folder}': {err.strerror}") \
            from err
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(fd)
        return None
    try:
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
    except OSError:
        pass
    return DomainLease(domain_id, fd, path)


def lease_free_domain(lock_dir: Path | None = None) -> DomainLease:
    """Lease a free domain of :data:`DOMAIN_RANGE`, starting from one derived from the pid
    and a per-process counter (so parallel workers start apart).

    Raises:
        RedresToolsError: every domain is leased.
    """
    ids = list(DOMAIN_RANGE)
    start = (os.getpid() * 7 + next(_counter) * 13) % len(ids)
    for k in range(len(ids)):
        lease = try_lease(ids[(start + k) % len(ids)], lock_dir)
        if lease is not None:
            return lease
    raise RedresToolsError(f"no free ROS_DOMAIN_ID in {ids[0]}..{ids[-1]} "
                           f"(all leased under {lock_dir or LOCK_DIR})")
