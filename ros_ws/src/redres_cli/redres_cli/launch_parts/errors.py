"""The errors of ``redres launch``, each with the exit code the command ends with.

:class:`LaunchError` is exit 1 (a run that failed) unless the raiser says otherwise: 2 for
what the user can fix before a run (a scenario, a taken domain, a node refusing its
parameters). :class:`Interrupted` is the user's SIGINT/SIGTERM (exit 130). All derive from
:class:`redres_cli.errors.RedresToolsError`, so one clause catches every redres error.
"""

from __future__ import annotations

from redres_cli.errors import RedresToolsError
from redres_core.errors import ExitCode

EXIT_OK, EXIT_FAIL, EXIT_USAGE, EXIT_INTERRUPTED = (ExitCode.OK, ExitCode.FAILURE,
                                                    ExitCode.USAGE, ExitCode.INTERRUPTED)


class LaunchError(RedresToolsError):
    """The launch failed; ``exit_code`` is the process exit code."""

    def __init__(self, message: str, exit_code: int = EXIT_FAIL) -> None:
        super().__init__(message)
        self.exit_code = exit_code


class NodeRefused(LaunchError):
    """A node refused a lifecycle transition (it logged why)."""

    def __init__(self, node: str, message: str) -> None:
        super().__init__(message)
        self.node = node


class Interrupted(RedresToolsError):
    """SIGINT/SIGTERM reached the launcher (caught by
    :meth:`redres_cli.launcher.Launch.run`: the run's summary says "interrupted", exit 130)."""

    exit_code = ExitCode.INTERRUPTED
