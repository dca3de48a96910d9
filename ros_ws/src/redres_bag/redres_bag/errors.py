"""The errors of the bag package: one family under :class:`redres_core.errors.RedresError`.
"""

from __future__ import annotations

from pathlib import Path

from redres_core.errors import RedresError


class BagError(RedresError):
    """Root of every error raised on purpose by :mod:`redres_bag`."""


class BagExistsError(BagError):
    """The bag directory to create exists already (bags are never overwritten).

    Attributes:
        path: the existing path.
    """

    def __init__(self, path: Path) -> None:
        super().__init__(f"{path}: bag exists already, not overwriting")
        self.path = Path(path)


class BagFormatError(BagError):
    """A path is not a (complete, readable) redres bag, or lacks required content.

    Attributes:
        path: the bag (or file) at fault.
        problem: what is wrong, one line.
    """

    def __init__(self, path: Path | str, problem: str) -> None:
        super().__init__(f"{path}: {problem}")
        self.path = Path(path)
        self.problem = problem


class BagWriteError(BagError):
    """A write cannot be done (writer closed, unknown topic, unserializable message, I/O)."""
