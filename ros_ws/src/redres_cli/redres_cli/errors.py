"""Exception root of :mod:`redres_cli` (bag, launch, study and CLI errors derive from it).

:class:`RedresToolsError` is a :class:`redres_core.errors.RedresError`, so one clause catches
every error raised on purpose by redres. Each error carries the exit code of the command it
ends (:class:`redres_core.errors.ExitCode`): ``USAGE`` (2, bad input) unless the class (or
the instance) says otherwise, e.g. ``FAILURE`` (1) for a node that did not answer.
"""

from __future__ import annotations

from redres_core.errors import ExitCode, RedresError


class RedresToolsError(RedresError):
    """A tool cannot do what was asked; the message names the culprit.

    Attributes:
        exit_code: the exit code of the command this error ends; bad input by default.
    """

    exit_code: int = ExitCode.USAGE
