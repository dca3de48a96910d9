"""The launch's child processes: how they start, how they stop, how their end reads.

Children run in their own sessions (a terminal's Ctrl-C reaches only the launcher, which
stops them in order) and, where util-linux ``setpriv`` exists, with a parent-death signal
(:func:`pdeathsig_prefix`), so they do not outlive a launcher that is killed. A child is
stopped with one signal, a grace period, then SIGKILL (:meth:`Proc.stop`). The launcher's
own SIGINT/SIGTERM only set a flag (:class:`SignalFlag`) that its polling loops check, so
the stop sequence runs from the main loop, not from a signal handler.
"""

from __future__ import annotations

import contextlib
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from redres_cli.launch_parts.errors import EXIT_USAGE, Interrupted, LaunchError

#: the period of every polling loop of the launch [s]
POLL_S = 0.02
#: a node's time to stop after its SIGINT before SIGKILL [s]
STOP_GRACE_S = 5.0

_SETPRIV = shutil.which("setpriv")


def pdeathsig_prefix(sig: str) -> list[str]:
    """``setpriv --pdeathsig SIG --`` (util-linux) if available: the child gets ``sig``
    when the launcher dies, even by SIGKILL. No ``preexec_fn`` (unsafe with the threads of
    the launcher's own rclpy participant)."""
    return [_SETPRIV, "--pdeathsig", sig, "--"] if _SETPRIV else []


@dataclass
class Proc:
    """One child process of the launch and its log file."""

    name: str
    popen: subprocess.Popen[bytes]
    log: Path
    stopped_by_us: bool = False

    def poll(self) -> int | None:
        return self.popen.poll()

    def send(self, sig: int) -> None:
        if self.popen.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                self.popen.send_signal(sig)

    def wait(self, timeout: float) -> int | None:
        """Wait up to ``timeout`` s (polling); the exit code or None."""
        deadline = time.monotonic() + timeout
        while True:
            rc = self.popen.poll()
            if rc is not None or time.monotonic() >= deadline:
                return rc
            time.sleep(POLL_S)

    def stop(self, grace: float = STOP_GRACE_S, sig: int | None = signal.SIGINT) -> int:
        """Send ``sig`` (once; None: none, it was sent already), wait ``grace`` s, then
        SIGKILL; return the exit code. Never a second SIGINT: the nodes and the recorder
        take a second signal as "stop at once" (no statistics, no drain)."""
        self.stopped_by_us = True
        if sig is not None:
            self.send(sig)
        rc = self.wait(grace)
        if rc is None:
            with contextlib.suppress(ProcessLookupError):
                self.popen.kill()
            rc = self.popen.wait()
        return rc

    def tail(self, lines: int = 25) -> str:
        try:
            text = self.log.read_text(encoding="utf-8", errors="replace")
        except OSError:
            return "(no log)"
        return "\n".join(text.rstrip("\n").splitlines()[-lines:])


def describe_exit(rc: int | None) -> str:
    """``exit code 3`` / ``killed by SIGKILL`` / ``running``."""
    if rc is None:
        return "running"
    if rc < 0:
        try:
            return f"killed by {signal.Signals(-rc).name}"
        except ValueError:
            return f"killed by signal {-rc}"
    return f"exit code {rc}"


def node_executable(name: str) -> str:
    """The executable of node package ``name`` (exe = package name): where ``ros2 run``
    looks after ``colcon build`` (the ament index), else the venv, else PATH
    (:func:`redres_cli.installed.executable`)."""
    from redres_cli.installed import executable

    found = executable(name, name)
    if found is None:
        raise LaunchError(f"executable '{name}' not found (ament index, next to "
                          f"{sys.executable}, PATH); is the {name} package installed?",
                          EXIT_USAGE)
    return found


class SignalFlag:
    """SIGINT/SIGTERM -> a flag (restored on exit)."""

    def __init__(self) -> None:
        self.received: int | None = None
        self._old: dict[int, Any] = {}

    def __enter__(self) -> SignalFlag:
        for sig in (signal.SIGINT, signal.SIGTERM):
            self._old[sig] = signal.signal(sig, self._handle)
        return self

    def _handle(self, signum: int, _frame: Any) -> None:
        self.received = signum

    def __exit__(self, *exc: object) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)

    def check(self) -> None:
        if self.received is not None:
            raise Interrupted()
