"""redres_cli: the ``redres`` command line and the launcher."""

from redres_core import __version__

__all__ = ["__version__"]
