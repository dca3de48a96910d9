"""Exception hierarchy of :mod:`redres_core`.

Every error raised on purpose by the core derives from :class:`RedresError`, so a caller
(CLI, node) can catch the whole family with one clause and print its message, which always
names the culprit (a parameter, a file, a configuration).
"""

from __future__ import annotations

from enum import IntEnum


class ExitCode(IntEnum):
    """The one exit-code table of every redres command and node (README, docs/design.md).

    ``OK`` the command did what was asked and the run's verdict is ``ok``; ``FAILURE`` a
    tool or the graph failed (a node died, a timeout, a service that did not answer, a bag
    that does not hold what was published, I/O); ``USAGE`` bad input (scenario, parameter,
    bag, command line), nothing written; ``DIVERGED`` the run diverged; ``UNTRUE`` the run
    ended but its result does not hold (behind real time, off the path, foreign data: see
    :mod:`redres_core.verdict`); ``INTERRUPTED`` SIGINT/SIGTERM (128 + SIGINT, as shells do).
    """

    OK = 0
    FAILURE = 1
    USAGE = 2
    DIVERGED = 3
    UNTRUE = 4
    INTERRUPTED = 130


class RedresError(Exception):
    """Root of every error raised on purpose by redres (core, bag, analysis, nodes, CLI).

    Attributes:
        exit_code: the exit code of the command this error ends (bad input unless the
            class or the instance says otherwise).
    """

    exit_code: int = ExitCode.USAGE


class ConfigError(RedresError):
    """A scenario file or parameter value is missing, malformed, unknown or ill-typed.

    Attributes:
        name: the parameter (or file) at fault, when there is one.
    """

    def __init__(self, message: str, *, name: str | None = None) -> None:
        super().__init__(message)
        self.name = name


class ModelError(RedresError):
    """The robot model cannot be built or does not fit the task (e.g. missing frame)."""


class LawError(RedresError):
    """The control law cannot be evaluated (e.g. a non-finite input state)."""

