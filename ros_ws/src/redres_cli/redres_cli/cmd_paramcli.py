"""``redres param list|get|set|describe``: a thin client of a node's parameter services.

It talks to the standard rcl_interfaces services of the node (``<node>/get_parameters``,
``set_parameters``, ``describe_parameters``, ``list_parameters``), so it works on any ROS 2
node, and ``ros2 param ...`` works the same on the redres nodes. Output follows
``ros2 param``: ``Set parameter successful`` or ``Setting parameter failed: <the node's
reason>`` on stderr; ``Double value is: 2.0``.

Exit codes (:class:`redres_core.errors.ExitCode`): 0 done; 2 bad input (a malformed node
name or timeout, a parameter the node does not declare, a value the node refuses: out of
range, wrong type, read-only, refused by its callback); 1 the node did not answer: not
found, or a service that did not answer, named in the one error line.

Deadlines: every wait ends. ``--timeout S`` (default 5 s) bounds the wait for the node's
services to appear and for each answer (``--service-timeout`` for the answers alone); this
process's own ROS start and stop are bounded by
:data:`redres_cli.nodeclient.LOCAL_DEADLINE_S`; a watchdog thread ends the process with the
line naming what did not end if a call inside ROS 2 does not return (:class:`_Watchdog`).
That machinery (the wait for one node's services and for each answer, under deadlines) is
:mod:`redres_cli.nodeclient`, shared with ``redres lifecycle``.

Discovery: only the services the verb needs are waited for (``set``: describe_parameters
and set_parameters), not the whole graph; the client node has no services of its own and
publishes nothing on the graph (its parameter events go to a private hidden topic); with
Fast DDS and no profile of the user's it starts with ``redres launch``'s profile
(:data:`redres_cli.launcher.DDS_PROFILE_XML`: fast initial announcements, 100 ms
heartbeats), as the launched nodes do. What bounds the wait is the node's side: a node past
its start-up is met at its next periodic participant announcement (Fast DDS: every 3 s),
whatever this client's profile; ``bench/bench_paramcli.py`` measures both.

One difference from ``ros2 param set``: VALUE (read as YAML, like ros2) is converted to the
parameter's declared type when that is unambiguous, found with describe_parameters:
an integer (or ``nan``/``inf``) for a double, a list of numbers for a double array, any
scalar for a string. So ``redres param set /redres_controller k 1`` sends ``k = 1.0``
where ``ros2 param set`` would send an integer (which rclpy refuses for a double unless
the node converts it).

Lost answers (rmw_fastrtps drops a service's answer when the client's reader is not yet
matched at the server, ros2/rmw_fastrtps#842): a read-only request (get, describe, list)
without an answer at half its deadline is sent once more, the first answer taken; a set is
never sent twice (a second identical change would show twice in a run's
/parameter_events): without an answer it is checked with get_parameters before giving up,
and reported done if the node holds the value sent.
"""

from __future__ import annotations

import argparse
import math
import sys
from typing import Any, TextIO

import yaml

from redres_cli.nodeclient import (
    NodeCallError,
    NodeInputError,
    NodeSession,
    Watchdog,
    add_common,
    done,
    guarded,
    session,
)
from redres_core.errors import ExitCode
from redres_core.params import yaml_load

#: this command's name in its error lines
COMMAND = "redres param"

_TYPE_NAMES = {0: "not set", 1: "boolean", 2: "integer", 3: "double", 4: "string",
               5: "byte array", 6: "boolean array", 7: "integer array", 8: "double array",
               9: "string array"}
_GET_LABELS = {1: "Boolean value is:", 2: "Integer value is:", 3: "Double value is:",
               4: "String value is:", 5: "Byte values are:", 6: "Boolean values are:",
               7: "Integer values are:", 8: "Double values are:", 9: "String values are:"}


#: The node did not answer (not found, or a service without an answer); exit 1.
ParamCliError = NodeCallError
#: Bad input: a node name, an undeclared parameter, a value the node refuses; exit 2.
ParamInputError = NodeInputError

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


def _same_value(a: Any, b: Any) -> bool:
    return int(a.type) == int(b.type) and value_to_python(a) == value_to_python(b)


# --------------------------------------------------------------------------------------
# ROS side (the sessions of :mod:`redres_cli.nodeclient`)
# --------------------------------------------------------------------------------------
class _Watchdog(Watchdog):
    """The :class:`redres_cli.nodeclient.Watchdog` of ``redres param`` (its line names
    the command)."""

    def __init__(self) -> None:
        super().__init__(COMMAND)


def _service_types() -> dict[str, Any]:
    from rcl_interfaces.srv import DescribeParameters, GetParameters, ListParameters, SetParameters

    return {"get_parameters": GetParameters, "set_parameters": SetParameters,
            "describe_parameters": DescribeParameters, "list_parameters": ListParameters}


class _Session(NodeSession):
    """A :class:`NodeSession` with the parameter services' requests."""

    def describe(self, names: list[str]) -> list[Any]:
        from rcl_interfaces.srv import DescribeParameters

        return list(self.call("describe_parameters",
                              DescribeParameters.Request(names=names)).descriptors)

    def get(self, names: list[str]) -> list[Any]:
        from rcl_interfaces.srv import GetParameters

        return list(self.call("get_parameters", GetParameters.Request(names=names)).values)


def _session(args: argparse.Namespace, services: list[str]) -> _Session:
    return session(args, _Session, "param", _service_types(), services)


def cmd_get(args: argparse.Namespace, out: TextIO = sys.stdout) -> int:
    """``redres param get NODE NAME``."""
    with _session(args, ["get_parameters"]) as s:
        values = s.get([args.parameter_name])
        if not values:
            raise ParamInputError(f"parameter '{args.parameter_name}' is not declared by "
                                  f"{s.target}")
        pvalue = values[0]
        label = _GET_LABELS.get(int(pvalue.type))
        if label is None:
            print("Parameter not set.", file=out)
        else:
            text = str(value_to_python(pvalue))
            print(text if args.hide_type else f"{label} {text}", file=out)
        return done(args, ExitCode.OK)


def cmd_set(args: argparse.Namespace, out: TextIO = sys.stdout) -> int:
    """``redres param set NODE NAME VALUE``."""
    from rcl_interfaces.msg import Parameter
    from rcl_interfaces.srv import SetParameters

    name = args.parameter_name
    with _session(args, ["describe_parameters", "set_parameters"]) as s:
        descriptors = s.describe([name])
        if not descriptors:  # rclpy's own reason would be "undeclared parameter(s): []"
            print(f"Setting parameter failed: parameter '{name}' is not declared by "
                  f"{s.target}", file=sys.stderr)
            return done(args, ExitCode.USAGE)
        value = to_parameter_value(args.value, int(descriptors[0].type) or None)
        request = SetParameters.Request(parameters=[Parameter(name=name, value=value)])
        try:
            response = s.call("set_parameters", request, resend=False)
        except ParamCliError as err:
            if not _holds(s, name, value, err):
                raise
            print("Set parameter successful", file=out)
            print(f"redres param: warning: the answer of {s.target}/set_parameters was "
                  f"lost; {s.target}/get_parameters shows {name} = "
                  f"{value_to_python(value)}", file=sys.stderr)
            return done(args, ExitCode.OK)
        if len(response.results) != 1:
            raise ParamCliError(f"{s.target}/set_parameters answered "
                                f"{len(response.results)} results for 1 parameter")
        result = response.results[0]
        if result.successful:
            print("Set parameter successful"
                  + (f": {result.reason}" if result.reason else ""), file=out)
            return done(args, ExitCode.OK)
        print("Setting parameter failed" + (f": {result.reason}" if result.reason else ""),
              file=sys.stderr)
        return done(args, ExitCode.USAGE)


def _holds(s: _Session, name: str, value: Any, lost: ParamCliError) -> bool:
    """After a set without an answer: whether the node holds ``value`` (asked once with
    get_parameters); else raise the error, saying what get_parameters showed."""
    try:
        s.wait_for(["get_parameters"])
        values = s.get([name])
    except ParamCliError as err:
        raise ParamCliError(f"{lost}; asking {s.target}/get_parameters failed too: "
                            f"{err}") from lost
    if values and _same_value(values[0], value):
        return True
    held = value_to_python(values[0]) if values else "(none)"
    raise ParamCliError(f"{lost}; {s.target}/get_parameters shows {name} = {held}, "
                        f"not the value sent") from lost


def cmd_describe(args: argparse.Namespace, out: TextIO = sys.stdout) -> int:
    """``redres param describe NODE NAME [NAME ...]``."""
    with _session(args, ["describe_parameters"]) as s:
        descriptors = s.describe(list(args.parameter_names))
        if len(descriptors) != len(args.parameter_names):
            raise ParamInputError(f"{s.target} does not declare "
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
        return done(args, ExitCode.OK)


def cmd_list(args: argparse.Namespace, out: TextIO = sys.stdout) -> int:
    """``redres param list NODE``."""
    from rcl_interfaces.srv import ListParameters

    services = ["list_parameters"] + (["describe_parameters"] if args.param_type else [])
    with _session(args, services) as s:
        request = ListParameters.Request(prefixes=list(args.param_prefixes or []),
                                         depth=ListParameters.Request.DEPTH_RECURSIVE)
        names = sorted(s.call("list_parameters", request).result.names)
        types: dict[str, str] = {}
        if args.param_type and names:
            for d in s.describe(names):
                types[d.name] = _TYPE_NAMES.get(int(d.type), str(d.type))
        for name in names:
            print(f"  {name} (type: {types.get(name, '?')})" if args.param_type
                  else f"  {name}", file=out)
        return done(args, ExitCode.OK)


def add(sub: Any) -> None:
    """Add ``redres param`` and its verbs."""
    p = sub.add_parser("param", help="get, set, list or describe a node's parameters",
                       description="Talk to a running node's parameter services (like "
                       "'ros2 param'). The node is looked up in the current ROS_DOMAIN_ID. "
                       "Exit 0 done, 2 bad input (a value the node refuses included), 1 the "
                       "node did not answer within --timeout.")
    verbs = p.add_subparsers(dest="verb", required=True, metavar="VERB")

    g = verbs.add_parser("get", help="print a parameter's value")
    add_common(g)
    g.add_argument("parameter_name", metavar="NAME")
    g.add_argument("--hide-type", action="store_true", help="print the value only")
    g.set_defaults(func=guarded(COMMAND)(cmd_get))

    s = verbs.add_parser("set", help="set a parameter (VALUE read as YAML)",
                         description="Set a parameter. VALUE is read as YAML and converted "
                         "to the declared type when unambiguous (1 -> 1.0 for a double).")
    add_common(s)
    s.add_argument("parameter_name", metavar="NAME")
    s.add_argument("value", metavar="VALUE")
    s.set_defaults(func=guarded(COMMAND)(cmd_set))

    d = verbs.add_parser("describe", help="print a parameter's type, description, range")
    add_common(d)
    d.add_argument("parameter_names", metavar="NAME", nargs="+")
    d.set_defaults(func=guarded(COMMAND)(cmd_describe))

    lst = verbs.add_parser("list", help="list a node's parameters")
    add_common(lst)
    lst.add_argument("--param-type", action="store_true", help="also print each type")
    lst.add_argument("--param-prefixes", nargs="+", default=[], metavar="PREFIX",
                     help="only parameters with these prefixes")
    lst.set_defaults(func=guarded(COMMAND)(cmd_list))
