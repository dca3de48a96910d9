"""The two private rclpy attributes redres depends on, in one place.

rclpy 7.1 (Jazzy) has no public API for either:

* ``Node._parameter_overrides``: the parameters given to a node (params file, ``-p``)
  before they are declared. :func:`redres_ros.params.declare_schema_params` reads it to
  refuse a name the schema does not know (a typo in a params file would otherwise be
  ignored silently).
* ``Node._time_source._clock_sub``: the ``/clock`` subscription of ``use_sim_time``.
  :func:`redres_ros.common.guard_time_source` wraps its callback, because rclpy's
  ``TimeSource.clock_callback`` raises on a negative stamp and kills the node.

Each accessor raises :class:`RclpyChanged` when the attribute is gone or has another type,
so a new rclpy fails loudly here (and in ``tests/nodes/test_rclpy_private.py``) instead of
silently skipping a check.
"""

from __future__ import annotations

from typing import Any

from rclpy.node import Node

from redres_core.errors import ExitCode, RedresError


class RclpyChanged(RedresError):
    """An rclpy private attribute redres relies on is gone or changed."""

    exit_code = ExitCode.FAILURE


def parameter_overrides(node: Node) -> dict[str, Any]:
    """The node's parameter overrides ``{name: rclpy.parameter.Parameter}``."""
    overrides = getattr(node, "_parameter_overrides", None)
    if not isinstance(overrides, dict):
        raise RclpyChanged("rclpy.node.Node._parameter_overrides is gone or not a dict "
                           f"(rclpy changed; got {type(overrides).__name__})")
    return overrides


def clock_subscription(node: Node) -> Any | None:
    """The ``/clock`` subscription of the node's time source (None without use_sim_time)."""
    source = getattr(node, "_time_source", None)
    if source is None or not hasattr(source, "_clock_sub"):
        raise RclpyChanged("rclpy.node.Node._time_source._clock_sub is gone (rclpy changed)")
    sub = source._clock_sub
    if sub is not None and not hasattr(sub, "callback"):
        raise RclpyChanged("the time source's /clock subscription has no 'callback' "
                           "(rclpy changed)")
    return sub
