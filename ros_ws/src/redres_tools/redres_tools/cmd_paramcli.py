"""``redres param list|get|set|describe``: a thin client of a node's parameter services.

It talks to the standard rcl_interfaces services of the node (``<node>/get_parameters``,
``set_parameters``, ``describe_parameters``, ``list_parameters``) through
:class:`rclpy.parameter_client.AsyncParameterClient`, so it works on any ROS 2 node, and
``ros2 param ...`` works the same on the redres nodes. Output and exit codes follow
``ros2 param``: ``Set parameter successful`` (exit 0) or ``Setting parameter failed:
<the node's reason>`` on stderr (exit 1); ``Double value is: 2.0``.

One difference from ``ros2 param set``: VALUE (read as YAML, like ros2) is converted to the
parameter's declared type when that is unambiguous, found with describe_parameters:
an integer (or ``nan``/``inf``) for a double, a list of numbers for a double array, any
scalar for a string. So ``redres param set /redres_controller k 1`` sends ``k = 1.0``
where ``ros2 param set`` would send an integer (which rclpy refuses for a double unless
the node converts it).

The node is looked up in the current ``ROS_DOMAIN_ID`` (and discovery range); a node
that does not answer within ``--timeout`` is a clear error naming both.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from typing import Any

import yaml

from redres_core.params import yaml_load

from redres_tools.cli import register
from redres_tools.errors import RedresToolsError

EXIT_OK, EXIT_FAIL = 0, 1

_TYPE_NAMES = {0: "not set", 1: "boolean", 2: "integer", 3: "double", 4: "string",
               5: "byte array", 6: "boolean array", 7: "integer array", 8: "double array",
               9: "string array"}
_GET_LABELS = {1: "Boolean value is:", 2: "Integer value is:", 3: "Double value is:",
               4: "String value is:", 5: "Byte values are:", 6: "Boolean values are:",
               7: "Integer values are:", 8: "Double values are:", 9: "String values are:"}


class ParamCliError(RedresToolsError):
    """A parameter request failed (exit code 1)."""

    exit_code = EXIT_FAIL


def absolute_node_name(name: str) -> str:
    """``redres_controller`` -> ``/redres_controller`` (as ros2 does)."""
    name = name.strip()
    return name if name.startswith("/") else f"/{name}"


def _domain_text() -> str:
    return f"ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID', '0 (unset)')}"


# --------------------------------------------------------------------------------------
# value parsing and conversion (no ROS needed except the message types)
# --------------------------------------------------------------------------------------
def parse_value(text: str) -> Any:
    """``ros2 param set``'s reading of VALUE: YAML, else the text itself."""
    try:
        value = yaml_load(text)       # YAML 1.2 floats (1e308), as rcl reads them
    except yaml.YAMLError:
        return text
    return text if value is None else value


def _is_number(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


_NONFINITE = {"nan": math.nan, ".nan": math.nan, "inf": math.inf, ".inf": math.inf,
              "+inf": math.inf, "-inf": -math.inf, "-.inf": -math.inf, "+.inf": math.inf}


def to_parameter_value(text: str, declared_type: int | None) -> Any:
    """An ``rcl_interfaces/ParameterValue`` of VALUE ``text``, converted to
    ``declared_type`` (a ParameterType constant) when unambiguous."""
    from rcl_interfaces.msg import ParameterType, ParameterValue

    value = parse_value(text)
    out = ParameterValue()
    if declared_type == ParameterType.PARAMETER_DOUBLE:
        if isinstance(value, str) and value.strip().lower() in _NONFINITE:
            value = _NONFINITE[value.strip().lower()]
        if _is_number(value):
            out.type, out.double_value = ParameterType.PARAMETER_DOUBLE, float(value)
            return out
    elif declared_type == ParameterType.PARAMETER_DOUBLE_ARRAY:
        if isinstance(value, list) and value and all(_is_number(x) for x in value):
            out.type = ParameterType.PARAMETER_DOUBLE_ARRAY
            out.double_array_value = [float(x) for x in value]
            return out
    elif declared_type == ParameterType.PARAMETER_STRING:
        if not isinstance(value, (list, dict)):
            out.type, out.string_value = ParameterType.PARAMETER_STRING, (
                value if isinstance(value, str) else text)
            return out
    elif declared_type == ParameterType.PARAMETER_INTEGER_ARRAY:
        if isinstance(value, list) and value and all(
                isinstance(x, int) and not isinstance(x, bool) for x in value):
            out.type, out.integer_array_value = ParameterType.PARAMETER_INTEGER_ARRAY, value
            return out
    return _guess(value, text)


def _guess(value: Any, text: str) -> Any:
    """rclpy.parameter.get_parameter_value's mapping (what ros2 param set sends)."""
    from rcl_interfaces.msg import ParameterType, ParameterValue

    out = ParameterValue()
    if isinstance(value, bool):
        out.type, out.bool_value = ParameterType.PARAMETER_BOOL, value
    elif isinstance(value, int):
        out.type, out.integer_value = ParameterType.PARAMETER_INTEGER, value
    elif isinstance(value, float):
        out.type, out.double_value = ParameterType.PARAMETER_DOUBLE, value
    elif isinstance(value, list) and value and all(isinstance(v, bool) for v in value):
        out.type, out.bool_array_value = ParameterType.PARAMETER_BOOL_ARRAY, value
    elif isinstance(value, list) and value and all(
            isinstance(v, int) and not isinstance(v, bool) for v in value):
        out.type, out.integer_array_value = ParameterType.PARAMETER_INTEGER_ARRAY, value
    elif isinstance(value, list) and value and all(isinstance(v, float) for v in value):
        out.type, out.double_array_value = ParameterType.PARAMETER_DOUBLE_ARRAY, value
    elif isinstance(value, list) and value and all(isinstance(v, str) for v in value):
        out.type, out.string_array_value = ParameterType.PARAMETER_STRING_ARRAY, value
    else:
        out.type = ParameterType.PARAMETER_STRING
        out.string_value = value if isinstance(value, str) else text
    return out


def value_to_python(pvalue: Any) -> Any:
    """The Python value of an ``rcl_interfaces/ParameterValue`` (None if not set)."""
    kind = int(pvalue.type)
    attr = {1: "bool_value", 2: "integer_value", 3: "double_value", 4: "string_value",
            5: "byte_array_value", 6: "bool_array_value", 7: "integer_array_value",
            8: "double_array_value", 9: "string_array_value"}.get(kind)
    if attr is None:
        return None
    value = getattr(pvalue, attr)
    if kind >= 5:
        return [x for x in value]
    return value


# --------------------------------------------------------------------------------------
# ROS side
# --------------------------------------------------------------------------------------
class _Session:
    """rclpy context + node + AsyncParameterClient of one remote node."""

    def __init__(self, node_name: str, timeout: float, service_timeout: float) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from rclpy.parameter_client import AsyncParameterClient
        from rclpy.signals import SignalHandlerOptions

        self.target = absolute_node_name(node_name)
        self.service_timeout = service_timeout
        self.context = rclpy.Context()
        rclpy.init(args=[], context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        try:
            self.node = Node(f"redres_param_{os.getpid()}", context=self.context,
                             start_parameter_services=False, enable_rosout=False)
            self.executor = SingleThreadedExecutor(context=self.context)
            self.executor.add_node(self.node)
            self.client = AsyncParameterClient(self.node, self.target)
            self._wait_for_node(timeout)
        except BaseException:
            self.close()
            raise

    def _wait_for_node(self, timeout: float) -> None:
        import time

        deadline = time.monotonic() + timeout
        while not self.client.services_are_ready():
            if time.monotonic() >= deadline:
                names = sorted(
                    (ns.rstrip("/") + "/" + n) for n, ns in
                    self.node.get_node_names_and_namespaces()
                    if not n.startswith("redres_param_"))
                seen = f"; nodes seen: {', '.join(names)}" if names else "; no nodes seen"
                raise ParamCliError(f"node {self.target} not found in {_domain_text()} "
                                    f"(waited {timeout:g} s for its parameter services"
                                    f"{seen})")
            time.sleep(0.02)

    def call(self, future: Any, what: str) -> Any:
        self.executor.spin_until_future_complete(future, timeout_sec=self.service_timeout)
        if not future.done():
            raise ParamCliError(f"no answer from {self.target}/{what} within "
                                f"{self.service_timeout:g} s")
        if future.exception() is not None:
            raise ParamCliError(f"{self.target}/{what} failed: {future.exception()}")
        return future.result()

    def describe(self, names: list[str]) -> list[Any]:
        return list(self.call(self.client.describe_parameters(names),
                              "describe_parameters").descriptors)

    def close(self) -> None:
        import rclpy

        try:
            if getattr(self, "executor", None) is not None:
                self.executor.shutdown()
            if getattr(self, "node", None) is not None:
                self.node.destroy_node()
        finally:
            rclpy.try_shutdown(context=self.context)

    def __enter__(self) -> _Session:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _session(args: argparse.Namespace) -> _Session:
    return _Session(args.node_name, args.timeout, args.service_timeout)


def _guarded(func: Any) -> Any:
    """Run a verb with fd 1 guarded (see :mod:`redres_tools.stdio`); ``out`` for results."""
    import functools

    from redres_tools.stdio import real_stdout

    @functools.wraps(func)
    def run(args: argparse.Namespace) -> int:
        with real_stdout() as out:
            return int(func(args, out))

    return run


def _format_value(pvalue: Any) -> str:
    value = value_to_python(pvalue)
    return str(value)


def cmd_get(args: argparse.Namespace, out: Any = sys.stdout) -> int:
    """``redres param get NODE NAME``."""
    with _session(args) as s:
        response = s.call(s.client.get_parameters([args.parameter_name]), "get_parameters")
        if not response.values:
            raise ParamCliError(f"parameter '{args.parameter_name}' is not declared by "
                                f"{s.target}")
        pvalue = response.values[0]
        label = _GET_LABELS.get(int(pvalue.type))
        if label is None:
            print("Parameter not set.", file=out)
            return EXIT_FAIL
        text = _format_value(pvalue)
        print(text if args.hide_type else f"{label} {text}", file=out)
    return EXIT_OK


def cmd_set(args: argparse.Namespace, out: Any = sys.stdout) -> int:
    """``redres param set NODE NAME VALUE``."""
    from rcl_interfaces.msg import Parameter

    with _session(args) as s:
        descriptors = s.describe([args.parameter_name])
        if not descriptors:  # rclpy's own reason would be "undeclared parameter(s): []"
            print(f"Setting parameter failed: parameter '{args.parameter_name}' is not "
                  f"declared by {s.target}", file=sys.stderr)
            return EXIT_FAIL
        declared = int(descriptors[0].type) or None
        param = Parameter(name=args.parameter_name,
                          value=to_parameter_value(args.value, declared))
        response = s.call(s.client.set_parameters([param]), "set_parameters")
        if len(response.results) != 1:
            raise ParamCliError(f"{s.target}/set_parameters answered "
                                f"{len(response.results)} results for 1 parameter")
        result = response.results[0]
        if result.successful:
            print("Set parameter successful"
                  + (f": {result.reason}" if result.reason else ""), file=out)
            return EXIT_OK
        print("Setting parameter failed" + (f": {result.reason}" if result.reason else ""),
              file=sys.stderr)
        return EXIT_FAIL


def cmd_describe(args: argparse.Namespace, out: Any = sys.stdout) -> int:
    """``redres param describe NODE NAME [NAME ...]``."""
    with _session(args) as s:
        descriptors = s.describe(list(args.parameter_names))
        if len(descriptors) != len(args.parameter_names):
            raise ParamCliError(f"{s.target} does not declare "
                                f"{', '.join(args.parameter_names)} (or one of them)")
        for d in descriptors:
            print("Parameter name:", d.name, file=out)
            print("  Type:", _TYPE_NAMES.get(int(d.type), f"unknown ({d.type})"), file=out)
            if d.description:
                print("  Description:", d.description, file=out)
            print("  Constraints:", file=out)
            if d.read_only:
                print("    Read only: true", file=out)
            ranges = list(d.floating_point_range) + list(d.integer_range)
            if ranges:
                print("    Min value:", ranges[0].from_value, file=out)
                print("    Max value:", ranges[0].to_value, file=out)
                if ranges[0].step:
                    print("    Step:", ranges[0].step, file=out)
            if d.additional_constraints:
                print("    Additional constraints:", d.additional_constraints, file=out)
    return EXIT_OK


def cmd_list(args: argparse.Namespace, out: Any = sys.stdout) -> int:
    """``redres param list NODE``."""
    with _session(args) as s:
        prefixes = list(args.param_prefixes or [])
        response = s.call(s.client.list_parameters(prefixes or None), "list_parameters")
        names = sorted(response.result.names)
        types: dict[str, str] = {}
        if args.param_type and names:
            for d in s.describe(names):
                types[d.name] = _TYPE_NAMES.get(int(d.type), str(d.type))
        for name in names:
            print(f"  {name} (type: {types.get(name, '?')})" if args.param_type
                  else f"  {name}", file=out)
    return EXIT_OK


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("node_name", metavar="NODE", help="node name, e.g. /redres_controller")
    p.add_argument("--timeout", type=float, default=5.0, metavar="S",
                   help="wait this long for the node to appear (default %(default)s s)")
    p.add_argument("--service-timeout", type=float, default=5.0, metavar="S",
                   help="wait this long for each service answer (default %(default)s s)")


@register
def add(sub: Any) -> None:
    """Add ``redres param`` and its verbs."""
    p = sub.add_parser("param", help="get, set, list or describe a node's parameters",
                       description="Talk to a running node's parameter services (like "
                       "'ros2 param'). The node is looked up in the current ROS_DOMAIN_ID.")
    verbs = p.add_subparsers(dest="verb", required=True, metavar="VERB")

    g = verbs.add_parser("get", help="print a parameter's value")
    _common(g)
    g.add_argument("parameter_name", metavar="NAME")
    g.add_argument("--hide-type", action="store_true", help="print the value only")
    g.set_defaults(func=_guarded(cmd_get))

    s = verbs.add_parser("set", help="set a parameter (VALUE read as YAML)",
                         description="Set a parameter. VALUE is read as YAML and converted "
                         "to the declared type when unambiguous (1 -> 1.0 for a double).")
    _common(s)
    s.add_argument("parameter_name", metavar="NAME")
    s.add_argument("value", metavar="VALUE")
    s.set_defaults(func=_guarded(cmd_set))

    d = verbs.add_parser("describe", help="print a parameter's type, description, range")
    _common(d)
    d.add_argument("parameter_names", metavar="NAME", nargs="+")
    d.set_defaults(func=_guarded(cmd_describe))

    lst = verbs.add_parser("list", help="list a node's parameters")
    _common(lst)
    lst.add_argument("--param-type", action="store_true", help="also print each type")
    lst.add_argument("--param-prefixes", nargs="+", default=[], metavar="PREFIX",
                     help="only parameters with these prefixes")
    lst.set_defaults(func=_guarded(cmd_list))
