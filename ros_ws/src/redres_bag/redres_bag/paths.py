"""Bag paths, the one resolver every command uses: where a new bag goes (the default
``bags/<YYYYmmdd-HHMMSS>_<scenario>``), whether it may be created there, and which bag
folder a user's ``BAG`` argument (the folder, or the ``.mcap`` file inside it) names.
"""

from __future__ import annotations

import datetime as _dt
import os
import shutil
from pathlib import Path

from redres_bag.errors import BagFormatError
from redres_core.errors import RedresError

DEFAULT_BAG_ROOT = Path("bags")
#: a bag folder whose disk has less free space is refused [bytes].
MIN_FREE_BYTES = 16 * 2**20


def bag_dir(path: str | Path) -> Path:
    """The bag folder a ``BAG`` argument names: the folder, or the parent of an ``.mcap``
    file inside it (no check that it is a bag; see :func:`resolve_bag_dir`)."""
    p = Path(path)
    return p.parent if p.is_file() and p.suffix == ".mcap" else p


def resolve_bag_dir(path: str | Path) -> Path:
    """The bag folder of an existing bag path (the folder, or its ``.mcap`` file).

    Raises:
        BagFormatError: the path does not exist, or is a file that is not the ``.mcap``
            of a folder holding ``metadata.yaml``.
    """
    p = Path(path)
    if not p.exists():
        raise BagFormatError(p, "does not exist")
    if p.is_file():
        if p.suffix == ".mcap" and (p.parent / "metadata.yaml").is_file():
            return p.parent
        raise BagFormatError(p, "not a bag directory (expected a directory with metadata.yaml)")
    return p


def default_bag_path(scenario: str, *, root: Path = DEFAULT_BAG_ROOT,
                     now: _dt.datetime | None = None) -> Path:
    """``bags/<YYYYmmdd-HHMMSS>_<scenario>``, with a numeric suffix if that exists."""
    stamp = (now or _dt.datetime.now()).strftime("%Y%m%d-%H%M%S")
    base = root / f"{stamp}_{scenario}"
    path, n = base, 1
    while path.exists() or path.with_name(f".{path.name}.partial").exists():
        n += 1
        path = base.with_name(f"{base.name}_{n}")
    return path


def check_bag_target(path: Path) -> None:
    """Fail early if ``path`` exists or its parent cannot take a new bag.

    Raises:
        RedresError: naming the path and the reason.
    """
    if path.exists():
        raise RedresError(f"bag '{path}' already exists; refusing to overwrite it")
    parent = path.parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise RedresError(f"cannot create bag folder '{parent}': {err.strerror}") from err
    if not os.access(parent, os.W_OK | os.X_OK):
        raise RedresError(f"bag folder '{parent}' is not writable")
    free = shutil.disk_usage(parent).free
    if free < MIN_FREE_BYTES:
        raise RedresError(f"bag folder '{parent}' has only {free // 1024} KiB free")
