"""Exception root of :mod:`redres_tools` (bag errors derive from it too)."""

from __future__ import annotations


class RedresToolsError(Exception):
    """A tool cannot do what was asked; the message names the culprit."""
