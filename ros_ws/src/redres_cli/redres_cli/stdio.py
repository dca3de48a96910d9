"""A command's standard streams: its own stdout kept for its output, and a reader that goes
away (``redres analyze BAG | head -n 1``) handled quietly.

- :func:`real_stdout`: C-level noise (Fast DDS writes its log, e.g. "RTPS_TRANSPORT_SHM
  Error ... open_and_lock_file failed", to file descriptor 1) goes to stderr while a ROS
  participant lives in this process; the block prints its results on the stream it yields::

      with real_stdout() as out:
          ... rclpy work ...
          print(result, file=out)

- :func:`quiet_closed_pipes`: ``sys.stdout`` and ``sys.stderr`` are wrapped in
  :class:`PipeGuard` for the block. When the reader of a stream closes it, the write that
  meets the closed pipe (``BrokenPipeError``, EPIPE) points the stream's file descriptor at
  ``/dev/null`` (the recipe of the Python docs, "Note on SIGPIPE") and the command goes on:
  its work (a bag, an analysis folder) is completed and its exit code is its own (0, or 3
  for a diverged run, ...); only the output nobody reads any more is dropped.
"""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterator
from typing import Any, TextIO


class PipeGuard:
    """A text stream whose writes survive a reader that closed the pipe.

    The first ``BrokenPipeError`` of :meth:`write`/:meth:`flush` redirects the stream's file
    descriptor to ``/dev/null`` (so its buffered bytes, and the interpreter's flush at exit,
    go nowhere instead of raising) and sets :attr:`closed_by_reader`; every later write is
    dropped. Other attributes are those of the wrapped stream.
    """

    def __init__(self, stream: TextIO) -> None:
        self._stream = stream
        self.closed_by_reader = False

    def _drop(self) -> None:
        self.closed_by_reader = True
        with contextlib.suppress(OSError, ValueError, AttributeError):
            devnull = os.open(os.devnull, os.O_WRONLY)
            try:
                os.dup2(devnull, self._stream.fileno())
            finally:
                os.close(devnull)

    def write(self, text: str) -> int:
        """Write ``text``; after the reader went away, drop it. Returns ``len(text)``."""
        if self.closed_by_reader:
            return len(text)
        try:
            return self._stream.write(text)
        except BrokenPipeError:
            self._drop()
            return len(text)

    def writelines(self, lines: Any) -> None:
        for line in lines:
            self.write(line)

    def flush(self) -> None:
        try:
            self._stream.flush()
        except BrokenPipeError:
            self._drop()
            with contextlib.suppress(BrokenPipeError, OSError, ValueError):
                self._stream.flush()  # the buffered bytes, now to /dev/null

    def __getattr__(self, name: str) -> Any:
        return getattr(self._stream, name)


@contextlib.contextmanager
def quiet_closed_pipes() -> Iterator[tuple[PipeGuard, PipeGuard]]:
    """Wrap ``sys.stdout`` and ``sys.stderr`` in :class:`PipeGuard` for the block (flushed
    at its end, inside the guard); yield the two guards."""
    saved = sys.stdout, sys.stderr
    guards = (saved[0] if isinstance(saved[0], PipeGuard) else PipeGuard(saved[0]),
              saved[1] if isinstance(saved[1], PipeGuard) else PipeGuard(saved[1]))
    sys.stdout, sys.stderr = guards  # type: ignore[assignment]
    try:
        yield guards
    finally:
        for guard in guards:
            with contextlib.suppress(OSError, ValueError):
                guard.flush()
        sys.stdout, sys.stderr = saved


@contextlib.contextmanager
def real_stdout() -> Iterator[TextIO]:
    """Point fd 1 at stderr for the block; yield a text stream on the original stdout
    (a :class:`PipeGuard`: a reader that closed it is no error)."""
    try:
        sys.stdout.flush()
        saved = os.dup(1)
    except (OSError, ValueError, AttributeError):  # no real fd 1 (e.g. captured in tests)
        yield sys.stdout
        return
    raw = os.fdopen(os.dup(saved), "w", buffering=1, encoding="utf-8", errors="replace")
    out = PipeGuard(raw)
    try:
        os.dup2(2, 1)
        yield out  # type: ignore[misc]
    finally:
        out.flush()
        with contextlib.suppress(Exception):
            sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)
        with contextlib.suppress(OSError, ValueError):
            raw.close()
