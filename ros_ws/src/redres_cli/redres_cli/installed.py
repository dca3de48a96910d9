"""Where a full ROS install (``colcon build``; ``source install/setup.bash``) puts things.

``ros2 run PKG EXE`` runs ``<prefix>/lib/PKG/EXE``, the prefix found in the ament index
(``AMENT_PREFIX_PATH``); the scenario files are installed to ``share/redres_cli/config``.
The launcher and the commands look there first, then next to this Python (the project's
``.venv``), then on ``PATH``, so the same commands work in both set-ups.
"""

from __future__ import annotations

import os
import shutil
import sys
from pathlib import Path

from redres_core.errors import ConfigError

#: the package whose share/ holds the scenario files (config/*.yaml).
SCENARIO_PACKAGE = "redres_cli"


def _ament_prefix(package: str) -> Path | None:
    """The install prefix of ``package`` in the ament index, or None (no index, not there)."""
    if not os.environ.get("AMENT_PREFIX_PATH"):
        return None
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_prefix
    except ImportError:
        return None
    try:
        return Path(get_package_prefix(package))
    except (PackageNotFoundError, ValueError, LookupError):
        return None


def executable(package: str, name: str) -> str | None:
    """The executable ``name`` of ``package``: ament index, then the venv, then PATH."""
    prefix = _ament_prefix(package)
    if prefix is not None:
        exe = prefix / "lib" / package / name
        if os.access(exe, os.X_OK):
            return str(exe)
    local = Path(sys.executable).parent / name
    if local.exists():
        return str(local)
    return shutil.which(name)


def share_dirs(package: str) -> list[Path]:
    """Candidate ``share/<package>`` folders: the ament index's, this Python's prefix, and
    the source package itself (an editable install copies no data files; its ``config``
    links to the repository's)."""
    dirs = []
    prefix = _ament_prefix(package)
    if prefix is not None:
        dirs.append(prefix / "share" / package)
    dirs.append(Path(sys.prefix) / "share" / package)
    if package == SCENARIO_PACKAGE:
        dirs.append(Path(__file__).resolve().parents[1])
    return dirs


def resolve_scenario(text: str | os.PathLike[str]) -> Path:
    """The scenario file meant by ``text``: an existing path, else a scenario name
    (``linear`` or ``linear.yaml``) in ``./config``, else in ``share/redres_cli/config``
    (:func:`share_dirs`).

    Raises:
        ConfigError: nothing of that name, with the places looked in.
    """
    path = Path(text)
    if path.is_file():
        return path
    name = path.name if path.suffix == ".yaml" else path.name + ".yaml"
    places = [Path.cwd() / "config"] + [d / "config" for d in share_dirs(SCENARIO_PACKAGE)]
    if path.parent == Path("."):
        for folder in places:
            if (folder / name).is_file():
                return folder / name
    raise ConfigError(f"scenario '{text}' not found (looked for the file and for {name} in "
                      + ", ".join(str(p) for p in places) + ")", name=str(text))
