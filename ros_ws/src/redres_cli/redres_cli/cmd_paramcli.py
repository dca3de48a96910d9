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
process's own ROS start and stop are bounded by :data:`LOCAL_DEADLINE_S`; a watchdog
thread ends the process with the line naming what did not end if a call inside ROS 2 does
not return (:class:`_Watchdog`).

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
import contextlib
import faulthandler
import math
import os
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from typing import Any, TextIO

import yaml

from redres_cli.errors import RedresToolsError
from redres_core.errors import ExitCode
from redres_core.params import yaml_load

#: Deadline [s] of this process's own ROS 2 start (its DDS participant) and stop: local
#: work, normally well under a second; a bound against a hang, not a performance target.
LOCAL_DEADLINE_S = 15.0
#: How long [s] the watchdog lets a step overrun its deadline before it ends the process
#: (the steps end themselves at their deadline; the watchdog is the last resort).
WATCHDOG_GRACE_S = 2.0
#: After that, faulthandler's C thread (which needs no GIL) ends a process whose Python
#: threads cannot run (a call holding the GIL that does not return) [s].
FAULT_GRACE_S = 5.0
#: Polling period of the wait for the node's services [s] (a cheap local graph lookup).
POLL_S = 0.01
#: The client node's parameter events go here, not to the graph's /parameter_events.
PRIVATE_EVENTS_TOPIC = "/_redres_param/parameter_events"

_TYPE_NAMES = {0: "not set", 1: "boolean", 2: "integer", 3: "double", 4: "string",
               5: "byte array", 6: "boolean array", 7: "integer array", 8: "double array",
               9: "string array"}
_GET_LABELS = {1: "Boolean value is:", 2: "Integer value is:", 3: "Double value is:",
               4: "String value is:", 5: "Byte values are:", 6: "Boolean values are:",
               7: "Integer values are:", 8: "Double values are:", 9: "String values are:"}


class ParamCliError(RedresToolsError):
    """The node did not answer (not found, or a service without an answer); exit 1."""

    exit_code = ExitCode.FAILURE


class ParamInputError(RedresToolsError):
    """Bad input: a node name, an undeclared parameter, a value the node refuses; exit 2."""

    exit_code = ExitCode.USAGE


def absolute_node_name(name: str) -> str:
    """``redres_controller`` -> ``/redres_controller`` (as ros2 does).

    Raises:
        ParamInputError: not a valid ROS 2 node name (namespace and base name checked).
    """
    from rclpy.exceptions import InvalidNamespaceException, InvalidNodeNameException
    from rclpy.validate_namespace import validate_namespace
    from rclpy.validate_node_name import validate_node_name

    full = name.strip()
    full = full if full.startswith("/") else f"/{full}"
    namespace, _, base = full.rpartition("/")
    try:
        validate_node_name(base)
        validate_namespace(namespace or "/")
    except (InvalidNodeNameException, InvalidNamespaceException) as err:
        text = str(err).strip()
        reason = text.splitlines()[0].split(": ", 1)[-1] if text else type(err).__name__
        raise ParamInputError(f"invalid node name '{name}': {reason.rstrip(':')}") from err
    return full


def _domain_text() -> str:
    return f"ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID', '0 (unset)')}"


def _seconds(text: str) -> float:
    """argparse type of a deadline: a finite number of seconds > 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}' is not a number of seconds") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be finite and > 0 s (every wait ends), "
                                         f"got '{text}'")
    return value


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
# deadlines
# --------------------------------------------------------------------------------------
class _Watchdog:
    """Ends the process when the current step outlives its deadline by
    :data:`WATCHDOG_GRACE_S`: one line ``redres param: error: <step> did not end within
    S s`` on stderr, exit 1 (or the verb's own code once its result is printed, for a
    stop that hangs). The steps end themselves at their deadlines; this catches a call
    inside ROS 2 that does not return. If even this thread cannot run (a call that holds
    the GIL), faulthandler's C thread ends the process (exit 1, with the Python stacks on
    stderr) :data:`FAULT_GRACE_S` later.
    """

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._what = ""
        self._seconds = 0.0
        self._until = math.inf
        self._stopped = False
        #: the verb's exit code once its result is printed (None before)
        self.code: int | None = None
        self._fault_file: TextIO | None = sys.__stderr__
        self._thread = threading.Thread(target=self._run, name="redres-param-deadline",
                                        daemon=True)
        self._thread.start()

    def step(self, what: str, seconds: float) -> None:
        """Start step ``what`` (e.g. "the answer of /n/get_parameters"), due in ``seconds``."""
        with self._cond:
            self._what, self._seconds = what, seconds
            self._until = time.monotonic() + seconds + WATCHDOG_GRACE_S
            self._cond.notify_all()
        if self._fault_file is not None:
            try:
                faulthandler.dump_traceback_later(seconds + WATCHDOG_GRACE_S + FAULT_GRACE_S,
                                                  exit=True, file=self._fault_file)
            except (ValueError, OSError, AttributeError, RuntimeError):
                self._fault_file = None  # no usable fd 2 (e.g. captured): thread only

    def stop(self) -> None:
        """No more steps: disarm."""
        with self._cond:
            self._stopped = True
            self._cond.notify_all()
        if self._fault_file is not None:
            faulthandler.cancel_dump_traceback_later()
        self._thread.join(timeout=1.0)

    def _run(self) -> None:
        with self._cond:
            while not self._stopped:
                left = self._until - time.monotonic()
                if left > 0:
                    self._cond.wait(left if math.isfinite(left) else None)
                    continue
                code = ExitCode.FAILURE if self.code is None else self.code
                line = (f"redres param: error: {self._what} did not end within "
                        f"{self._seconds:g} s"
                        + ("" if self.code is None else " (after the result above)"))
                with contextlib.suppress(OSError):
                    os.write(2, (line + "\n").encode("utf-8", "replace"))
                os._exit(int(code))


@contextlib.contextmanager
def launcher_dds_profile() -> Iterator[str | None]:
    """``redres launch``'s Fast DDS profile for this process's participant, as the launched
    nodes have it, unless the RMW is not Fast DDS or the user has a profile of their own;
    yields the profile file (None when not used). The file lives for the block only (Fast
    DDS reads it when the participant is created)."""
    from redres_cli.launcher import _PROFILE_VARS, DDS_PROFILE_XML

    rmw = os.environ.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    if not rmw.startswith("rmw_fastrtps") or any(os.environ.get(v) for v in _PROFILE_VARS):
        yield None
        return
    fd, path = tempfile.mkstemp(prefix="redres-param-fastdds-", suffix=".xml")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(DDS_PROFILE_XML)
        os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] = path
        yield path
    finally:
        os.environ.pop("FASTRTPS_DEFAULT_PROFILES_FILE", None)
        with contextlib.suppress(OSError):
            os.unlink(path)


# --------------------------------------------------------------------------------------
# ROS side
# --------------------------------------------------------------------------------------
def _service_types() -> dict[str, Any]:
    from rcl_interfaces.srv import DescribeParameters, GetParameters, ListParameters, SetParameters

    return {"get_parameters": GetParameters, "set_parameters": SetParameters,
            "describe_parameters": DescribeParameters, "list_parameters": ListParameters}


class _Session:
    """An rclpy context and node in this process, with clients of the ``services`` of one
    remote node, every step under a deadline (:class:`_Watchdog`)."""

    def __init__(self, target: str, services: Sequence[str], *, timeout: float,
                 answer_timeout: float, watchdog: _Watchdog) -> None:
        self.target = target
        self.timeout = timeout
        self.answer_timeout = answer_timeout
        self.watchdog = watchdog
        self.context: Any = None
        self.node: Any = None
        self.executor: Any = None
        self.clients: dict[str, Any] = {}
        try:
            self._start()
            self.wait_for(services)
        except BaseException:
            self.close()
            raise

    def _start(self) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from rclpy.parameter import Parameter
        from rclpy.signals import SignalHandlerOptions

        self.watchdog.step("starting ROS 2 in this process (its DDS participant)",
                           LOCAL_DEADLINE_S)
        with launcher_dds_profile():
            self.context = rclpy.Context()
            rclpy.init(args=[], context=self.context,
                       signal_handler_options=SignalHandlerOptions.NO)
            self.node = Node(
                f"redres_param_{os.getpid()}", context=self.context,
                start_parameter_services=False, enable_rosout=False,
                cli_args=["--ros-args", "-r", f"/parameter_events:={PRIVATE_EVENTS_TOPIC}"],
                parameter_overrides=[Parameter("start_type_description_service",
                                               value=False)])
            self.executor = SingleThreadedExecutor(context=self.context)
            self.executor.add_node(self.node)

    def wait_for(self, services: Sequence[str]) -> None:
        """Create clients of ``services`` of the target node and wait (``timeout``) until
        each has a server.

        Raises:
            ParamCliError: naming the node and the services that did not appear.
        """
        types = _service_types()
        for name in services:
            if name not in self.clients:
                self.clients[name] = self.node.create_client(types[name],
                                                             f"{self.target}/{name}")
        names = ", ".join(f"{self.target}/{s}" for s in services)
        self.watchdog.step(f"the wait for {names}", self.timeout)
        deadline = time.monotonic() + self.timeout
        while True:
            missing = [s for s in services if not self.clients[s].service_is_ready()]
            if not missing:
                return
            if time.monotonic() >= deadline:
                raise ParamCliError(self._not_found(missing))
            time.sleep(POLL_S)

    def _not_found(self, missing: Sequence[str]) -> str:
        nodes = sorted((ns.rstrip("/") + "/" + n) for n, ns in
                       self.node.get_node_names_and_namespaces()
                       if not n.startswith("redres_param_"))
        services = ", ".join(f"{self.target}/{s}" for s in missing)
        if self.target in nodes:
            return (f"node {self.target} is in {_domain_text()} but {services} did not "
                    f"appear within {self.timeout:g} s")
        seen = f"nodes seen: {', '.join(nodes)}" if nodes else "no nodes seen"
        return (f"node {self.target} not found in {_domain_text()} (waited "
                f"{self.timeout:g} s for {services}; {seen})")

    def call(self, service: str, request: Any, *, resend: bool = True) -> Any:
        """Send ``request`` to ``<target>/<service>``; its answer within ``answer_timeout``.

        ``resend`` (read-only services): if no answer came within half the deadline, the
        request is sent once more and the first answer of either is taken (an answer lost
        by rmw_fastrtps, see the module docstring, does not cost the whole deadline).

        Raises:
            ParamCliError: no answer in time (naming the service), or the call failed.
        """
        client = self.clients[service]
        self.watchdog.step(f"the answer of {self.target}/{service}", self.answer_timeout)
        start = time.monotonic()
        deadline = start + self.answer_timeout
        resend_at = start + self.answer_timeout / 2 if resend else math.inf
        futures = [client.call_async(request)]
        answered: Any = None
        try:
            while answered is None:
                answered = next((f for f in futures if f.done()), None)
                if answered is not None:
                    break
                now = time.monotonic()
                if now >= deadline:
                    raise ParamCliError(
                        f"no answer from {self.target}/{service} within "
                        f"{self.answer_timeout:g} s (the node is in the graph: busy or "
                        f"blocked?)")
                if now >= resend_at and len(futures) == 1:
                    futures.append(client.call_async(request))
                until = deadline if len(futures) > 1 else min(deadline, resend_at)
                self.executor.spin_once(timeout_sec=min(0.1, max(1e-3, until - now)))
        finally:
            for f in futures:
                if not f.done():
                    client.remove_pending_request(f)
        if answered.exception() is not None:
            raise ParamCliError(f"{self.target}/{service} failed: {answered.exception()}")
        return answered.result()

    def describe(self, names: list[str]) -> list[Any]:
        from rcl_interfaces.srv import DescribeParameters

        return list(self.call("describe_parameters",
                              DescribeParameters.Request(names=names)).descriptors)

    def get(self, names: list[str]) -> list[Any]:
        from rcl_interfaces.srv import GetParameters

        return list(self.call("get_parameters", GetParameters.Request(names=names)).values)

    def close(self) -> None:
        import rclpy

        self.watchdog.step("stopping ROS 2 in this process", LOCAL_DEADLINE_S)
        try:
            if self.executor is not None:
                self.executor.shutdown()
            if self.node is not None:
                self.node.destroy_node()
        finally:
            if self.context is not None:
                rclpy.try_shutdown(context=self.context)

    def __enter__(self) -> _Session:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _session(args: argparse.Namespace, services: Sequence[str]) -> _Session:
    return _Session(args.target, services, timeout=args.timeout,
                    answer_timeout=args.service_timeout or args.timeout,
                    watchdog=args.watchdog)


def _guarded(func: Callable[[argparse.Namespace, TextIO], int]
             ) -> Callable[[argparse.Namespace], int]:
    """Run a verb with fd 1 guarded (see :mod:`redres_cli.stdio`), under a
    :class:`_Watchdog`; ``out`` for results."""
    import functools

    from redres_cli.stdio import real_stdout

    @functools.wraps(func)
    def run(args: argparse.Namespace) -> int:
        args.target = absolute_node_name(args.node_name)   # bad input before any ROS
        args.watchdog = _Watchdog()
        try:
            with real_stdout() as out:
                return int(func(args, out))
        finally:
            args.watchdog.stop()

    return run


def _done(args: argparse.Namespace, code: int) -> int:
    """The verb's result is printed: a stop that hangs keeps ``code``."""
    args.watchdog.code = int(code)
    return int(code)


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
        return _done(args, ExitCode.OK)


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
            return _done(args, ExitCode.USAGE)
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
            return _done(args, ExitCode.OK)
        if len(response.results) != 1:
            raise ParamCliError(f"{s.target}/set_parameters answered "
                                f"{len(response.results)} results for 1 parameter")
        result = response.results[0]
        if result.successful:
            print("Set parameter successful"
                  + (f": {result.reason}" if result.reason else ""), file=out)
            return _done(args, ExitCode.OK)
        print("Setting parameter failed" + (f": {result.reason}" if result.reason else ""),
              file=sys.stderr)
        return _done(args, ExitCode.USAGE)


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
        return _done(args, ExitCode.OK)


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
        return _done(args, ExitCode.OK)


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("node_name", metavar="NODE", help="node name, e.g. /redres_controller")
    p.add_argument("--timeout", type=_seconds, default=5.0, metavar="S",
                   help="deadline of each wait: for the node's services to appear and for "
                   "each answer (default %(default)s s); on expiry exit 1 naming the node "
                   "and what did not answer")
    p.add_argument("--service-timeout", type=_seconds, default=None, metavar="S",
                   help="deadline of each answer alone (default: --timeout)")


def add(sub: Any) -> None:
    """Add ``redres param`` and its verbs."""
    p = sub.add_parser("param", help="get, set, list or describe a node's parameters",
                       description="Talk to a running node's parameter services (like "
                       "'ros2 param'). The node is looked up in the current ROS_DOMAIN_ID. "
                       "Exit 0 done, 2 bad input (a value the node refuses included), 1 the "
                       "node did not answer within --timeout.")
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
