"""ROS_DOMAIN_ID leases: one lock file per domain under ``/tmp/redres-domains``.

A lease is an exclusive ``flock`` on ``<dir>/<id>.lock``, held for as long as the file
stays open, so it vanishes with its holder (no stale locks after a crash). Child processes
may inherit the descriptor (``pass_fds``) to keep the lease until the last of them exits.
``redres launch`` (when ROS_DOMAIN_ID is not set) and the test helpers take leases from the
same directory, so parallel runs never share a domain.

A second lock, ``<dir>/<id>.launch.lock``, says "a redres launch runs on this domain". Every
``redres launch`` holds it for its whole run, also on a domain the user exported
(:func:`claim_for_launch`), so a second launch on the same domain is refused at once,
without waiting for discovery, and :func:`lease_free_domain` never hands out a domain an
exported launch is using. The test helpers lease ``<id>.lock`` only: a test may lease a
domain and export it to launches.
"""

from __future__ import annotations

import fcntl
import itertools
import os
from pathlib import Path

from redres_cli.errors import RedresToolsError

LOCK_DIR = Path(os.environ.get("REDRES_DOMAIN_LOCK_DIR", "/tmp/redres-domains"))
#: domains handed out (0 is the ROS default, left to the user; <= 101 keeps Fast DDS's
#: default ports valid on Linux).
DOMAIN_RANGE = range(1, 101)
_counter = itertools.count()


class DomainBusy(RedresToolsError):
    """Another redres launch holds the domain's launch lock.

    Attributes:
        domain_id: the domain.
        holder: what the holder wrote into the lock file (its pid and command line), or "".
    """

    def __init__(self, domain_id: int, holder: str) -> None:
        who = f" ({holder})" if holder else ""
        super().__init__(f"another redres launch{who} runs on ROS_DOMAIN_ID={domain_id}")
        self.domain_id = domain_id
        self.holder = holder


class DomainLease:
    """An exclusive lease on one ROS_DOMAIN_ID (context manager; :meth:`release`).

    ``fd`` is the primary lock's descriptor; ``fds`` all of them (children that should keep
    the lease inherit these).
    """

    def __init__(self, domain_id: int, fd: int, path: Path,
                 extra_fds: tuple[int, ...] = ()) -> None:
        self.domain_id = domain_id
        self.fd = fd
        self.path = path
        self.extra_fds = extra_fds

    @property
    def fds(self) -> tuple[int, ...]:
        """Every open lock descriptor of the lease."""
        return tuple(fd for fd in (self.fd, *self.extra_fds) if fd >= 0)

    def release(self) -> None:
        """Give the domain back (idempotent)."""
        fds, self.fd, self.extra_fds = self.fds, -1, ()
        for fd in fds:
            try:
                os.close(fd)
            except OSError:
                pass

    def __enter__(self) -> DomainLease:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()

    def __repr__(self) -> str:
        return f"DomainLease({self.domain_id})"


def _lock(path: Path, note: str) -> int | None:
    """An exclusive non-blocking flock on ``path`` (created if missing), its descriptor with
    ``note`` written into the file; None if another process holds it."""
    folder = path.parent
    try:
        folder.mkdir(parents=True, exist_ok=True)
        try:
            os.chmod(folder, 0o1777)
        except OSError:
            pass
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
        os.write(fd, f"{note}\n".encode())
    except OSError:
        pass
    return fd


def _launch_lock_path(domain_id: int, lock_dir: Path | None) -> Path:
    return Path(lock_dir or LOCK_DIR) / f"{domain_id}.launch.lock"


def _holder(path: Path) -> str:
    try:
        return path.read_text(encoding="utf-8", errors="replace").strip()
    except OSError:
        return ""


def _launch_note() -> str:
    try:
        cmd = Path("/proc/self/cmdline").read_bytes().replace(b"\0", b" ").decode(
            errors="replace").strip()
    except OSError:
        cmd = ""
    return f"pid {os.getpid()}" + (f": {cmd[:200]}" if cmd else "")


def try_lease(domain_id: int, lock_dir: Path | None = None) -> DomainLease | None:
    """Lease ``domain_id`` if no other process holds it, else None."""
    path = Path(lock_dir or LOCK_DIR) / f"{domain_id}.lock"
    fd = _lock(path, str(os.getpid()))
    return None if fd is None else DomainLease(domain_id, fd, path)


def lease_free_domain(lock_dir: Path | None = None, *,
                      for_launch: bool = False) -> DomainLease:
    """Lease a free domain of :data:`DOMAIN_RANGE`, starting from one derived from the pid
    and a per-process counter (so parallel workers start apart).

    A domain whose launch lock is held (a launch on an exported ROS_DOMAIN_ID) is skipped.
    ``for_launch``: the lease also holds the domain's launch lock (``redres launch``).

    Raises:
        RedresToolsError: every domain is leased.
    """
    ids = list(DOMAIN_RANGE)
    start = (os.getpid() * 7 + next(_counter) * 13) % len(ids)
    for k in range(len(ids)):
        domain_id = ids[(start + k) % len(ids)]
        lease = try_lease(domain_id, lock_dir)
        if lease is None:
            continue
        launch_fd = _lock(_launch_lock_path(domain_id, lock_dir), _launch_note())
        if launch_fd is None:        # an exported launch runs there
            lease.release()
            continue
        if for_launch:
            lease.extra_fds = (launch_fd,)
        else:
            os.close(launch_fd)
        return lease
    raise RedresToolsError(f"no free ROS_DOMAIN_ID in {ids[0]}..{ids[-1]} "
                           f"(all leased under {lock_dir or LOCK_DIR})")


def claim_for_launch(domain_id: int, lock_dir: Path | None = None) -> DomainLease:
    """The launch lock of a domain the user chose (exported ROS_DOMAIN_ID).

    Only the launch lock: the domain's lease (``<id>.lock``) may be held by whoever exported
    it (a test). Proves only that no other redres launch *using these lock files* runs
    there; the launcher still looks at the domain itself (discovery).

    Raises:
        DomainBusy: another redres launch holds it (its pid and command line named).
    """
    path = _launch_lock_path(domain_id, lock_dir)
    fd = _lock(path, _launch_note())
    if fd is None:
        raise DomainBusy(domain_id, _holder(path))
    return DomainLease(domain_id, fd, path)
