"""Exception hierarchy of :mod:`redres_core`.

Every error raised on purpose by the core derives from :class:`RedresError`, so a caller
(CLI, node) can catch the whole family with one clause and print its message, which always
names the culprit (a parameter, a file, a configuration).
"""

from __future__ import annotations


class RedresError(Exception):
    """Root of every redres_core error."""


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
