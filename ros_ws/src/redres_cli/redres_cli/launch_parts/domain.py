"""Which ``ROS_DOMAIN_ID`` a launch runs on, and the words for refusing one that is taken.

``ROS_DOMAIN_ID`` unset: a free domain leased, with its launch lock, from
:mod:`redres_cli.domains`; free by construction, so no pre-flight. Exported: that domain,
its launch lock claimed; another redres launch holding the lock is kept
(:attr:`DomainChoice.busy`) for the pre-flight, which also looks for any other graph
there (:meth:`redres_cli.launch_parts.probe.GraphProbe.wait_foreign_graph`). A refusal
is exit 2 (the input is to change: unset the variable or export an unused domain), and
comes before anything is started or recorded.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

from redres_cli.launch_parts.errors import EXIT_USAGE, LaunchError
from redres_core.errors import ExitCode

if TYPE_CHECKING:
    from redres_cli.domains import DomainBusy, DomainLease

_REMEDY = "unset ROS_DOMAIN_ID to let redres launch lease a free domain, or export an unused one"


@dataclass
class DomainChoice:
    """The launch's domain and what holds it for the launch."""

    domain_id: int
    #: the user exported ``ROS_DOMAIN_ID`` (the launch runs the pre-flight)
    exported: bool
    #: the lease or launch lock (inherited by the children; released at the end), or None
    lease: DomainLease | None
    #: another redres launch holds the exported domain's launch lock
    busy: DomainBusy | None


def pick_domain(environ: Mapping[str, str]) -> DomainChoice:
    """The user's ``ROS_DOMAIN_ID`` in ``environ`` (its launch lock claimed if free) or a
    free domain leased with its launch lock.

    Raises:
        LaunchError: the exported value is not an integer in 0..232 (exit 2).
    """
    from redres_cli.domains import DomainBusy, claim_for_launch, lease_free_domain

    given = environ.get("ROS_DOMAIN_ID", "").strip()
    if given:
        try:
            domain = int(given)
        except ValueError as err:
            raise LaunchError(f"ROS_DOMAIN_ID={given!r} is not an integer",
                              EXIT_USAGE) from err
        if not 0 <= domain <= 232:
            raise LaunchError(f"ROS_DOMAIN_ID={domain} is outside 0..232", EXIT_USAGE)
        try:
            return DomainChoice(domain, True, claim_for_launch(domain), None)
        except DomainBusy as err:
            return DomainChoice(domain, True, None, err)
    lease = lease_free_domain(for_launch=True)
    return DomainChoice(int(lease.domain_id), False, lease, None)


def preflight_refusal(domain_id: int, found: Sequence[str],
                      busy: DomainBusy | None) -> LaunchError | None:
    """The pre-flight's verdict on an exported domain: None if it is free, else the error
    naming what holds it (``found``: what the probe saw; ``busy``: another launch's lock)."""
    if not found and busy is None:
        return None
    what = "; ".join(found) if found else "no node seen yet"
    who = f"{busy} (nodes: {what})" if busy is not None else \
        f"another graph runs on ROS_DOMAIN_ID={domain_id}: {what}"
    return LaunchError(f"{who}; refusing to launch into it, nothing started or "
                       f"recorded; {_REMEDY}", int(ExitCode.USAGE))


def foreign_graph_refusal(domain_id: int, found: Sequence[str]) -> LaunchError:
    """The error for another graph seen after the launch's own processes started (no bag
    yet: the recorder creates it at the plant's first ``/clock``)."""
    return LaunchError(f"another graph runs on ROS_DOMAIN_ID={domain_id}: "
                       f"{'; '.join(found)}; refusing to start, nothing recorded; "
                       f"{_REMEDY}", int(ExitCode.USAGE))
