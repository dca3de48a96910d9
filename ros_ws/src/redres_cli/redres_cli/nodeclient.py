"""Talk to one remote node's services with a deadline on every wait: the body shared by
``redres param`` (:mod:`redres_cli.cmd_paramcli`) and ``redres lifecycle``
(:mod:`redres_cli.cmd_lifecycle`).

What a command gets here: the node name checked (:func:`absolute_node_name`, bad input
before any ROS), ``--timeout`` / ``--service-timeout`` (:func:`add_common`, finite and
> 0: every wait ends), an rclpy context and client node of its own (:class:`RosClient`)
started with ``redres launch``'s Fast DDS profile (:func:`launcher_dds_profile`), the wait
for just the services the verb needs of the target node and each answer under a deadline
(:class:`NodeSession`), and a watchdog thread that ends the process with one line naming
the step if a call inside ROS 2 does not return (:class:`Watchdog`).

Exit codes (:class:`redres_core.errors.ExitCode`): :class:`NodeInputError` 2 (bad input),
:class:`NodeCallError` 1 (the node was not found, or a service did not answer in time,
named in the one error line ``redres <cmd>: error: ...``).

Discovery: the client node has no services of its own and publishes nothing on the graph
(its parameter events go to a private hidden topic). What bounds the wait for a node past
its start-up is the node's side: it is met at its next periodic participant announcement
(Fast DDS: every 3 s), whatever this client's profile; ``bench/bench_paramcli.py``
measures it.

Lost answers (rmw_fastrtps drops a service's answer when the client's reader is not yet
matched at the server, ros2/rmw_fastrtps#842): :meth:`NodeSession.call` with ``resend``
(read-only requests) sends the request once more at half its deadline and takes the first
answer; a request that changes the node is sent once only, the command checks afterwards.
"""

from __future__ import annotations

import argparse
import contextlib
import faulthandler
import functools
import math
import os
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from typing import Any, Self, TextIO, TypeVar

from redres_cli.errors import RedresToolsError
from redres_core.errors import ExitCode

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
#: Default of ``--timeout`` [s]: each wait for the node's services and for each answer.
DEFAULT_TIMEOUT_S = 5.0
#: The commands with a client node of this module: node ``redres_<kind>_<pid>``, its
#: parameter events on ``/_redres_<kind>/parameter_events``. Nodes named like these are
#: left out of "nodes seen" (another redres client, not what the user looks for).
CLIENT_KINDS = ("param", "lifecycle")


class NodeCallError(RedresToolsError):
    """The node did not answer (not found, or a service without an answer); exit 1."""

    exit_code = ExitCode.FAILURE


class NodeInputError(RedresToolsError):
    """Bad input: a node name, or a request the node refuses; exit 2."""

    exit_code = ExitCode.USAGE


def absolute_node_name(name: str) -> str:
    """``redres_controller`` -> ``/redres_controller`` (as ros2 does).

    Raises:
        NodeInputError: not a valid ROS 2 node name (namespace and base name checked).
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
        raise NodeInputError(f"invalid node name '{name}': {reason.rstrip(':')}") from err
    return full


def domain_text() -> str:
    """``ROS_DOMAIN_ID=42``: where the node was looked for, for the error lines."""
    return f"ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID', '0 (unset)')}"


def seconds(text: str) -> float:
    """argparse type of a deadline: a finite number of seconds > 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}' is not a number of seconds") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be finite and > 0 s (every wait ends), "
                                         f"got '{text}'")
    return value


def is_client_node(name: str) -> bool:
    """Whether node base name ``name`` is one of these commands' client nodes."""
    return any(name.startswith(f"redres_{kind}_") for kind in CLIENT_KINDS)


# --------------------------------------------------------------------------------------
# deadlines
# --------------------------------------------------------------------------------------
class Watchdog:
    """Ends the process when the current step outlives its deadline by
    :data:`WATCHDOG_GRACE_S`: one line ``<command>: error: <step> did not end within S s``
    on stderr (``command`` e.g. ``redres param``), exit 1 (or the verb's own code once its
    result is printed, for a stop that hangs). The steps end themselves at their
    deadlines; this catches a call inside ROS 2 that does not return. If even this thread
    cannot run (a call that holds the GIL), faulthandler's C thread ends the process (exit
    1, with the Python stacks on stderr) :data:`FAULT_GRACE_S` later.
    """

    def __init__(self, command: str) -> None:
        self.command = command
        self._cond = threading.Condition()
        self._what = ""
        self._seconds = 0.0
        self._until = math.inf
        self._stopped = False
        #: the verb's exit code once its result is printed (None before)
        self.code: int | None = None
        self._fault_file: TextIO | None = sys.__stderr__
        self._thread = threading.Thread(
            target=self._run, name=f"{command.replace(' ', '-')}-deadline", daemon=True)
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
                line = (f"{self.command}: error: {self._what} did not end within "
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
    fd, path = tempfile.mkstemp(prefix="redres-cli-fastdds-", suffix=".xml")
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
class RosClient:
    """An rclpy context, node ``redres_<kind>_<pid>`` and executor in this process, its
    start and stop under :data:`LOCAL_DEADLINE_S` (:class:`Watchdog`)."""

    def __init__(self, kind: str, watchdog: Watchdog) -> None:
        if kind not in CLIENT_KINDS:
            raise ValueError(f"client kind '{kind}' is not one of {CLIENT_KINDS}")
        self.kind = kind
        self.watchdog = watchdog
        self.context: Any = None
        self.node: Any = None
        self.executor: Any = None
        try:
            self._start()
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
        events = f"/_redres_{self.kind}/parameter_events"  # not the graph's own topic
        with launcher_dds_profile():
            self.context = rclpy.Context()
            rclpy.init(args=[], context=self.context,
                       signal_handler_options=SignalHandlerOptions.NO)
            self.node = Node(
                f"redres_{self.kind}_{os.getpid()}", context=self.context,
                start_parameter_services=False, enable_rosout=False,
                cli_args=["--ros-args", "-r", f"/parameter_events:={events}"],
                parameter_overrides=[Parameter("start_type_description_service",
                                               value=False)])
            self.executor = SingleThreadedExecutor(context=self.context)
            self.executor.add_node(self.node)

    def other_nodes(self) -> list[tuple[str, str, str]]:
        """``(full name, name, namespace)`` of the nodes seen in the graph now, sorted,
        without the redres client nodes (:func:`is_client_node`)."""
        return sorted((ns.rstrip("/") + "/" + n, n, ns) for n, ns in
                      self.node.get_node_names_and_namespaces() if not is_client_node(n))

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

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class NodeSession(RosClient):
    """A :class:`RosClient` with clients of services of one remote node ``target``.

    ``types`` maps each service the command may use (``get_parameters``) to its type;
    ``services`` are waited for at the start (:meth:`wait_for`); ``hint`` ends the line of
    a node that is in the graph without them (e.g. "is it a lifecycle node?").
    """

    def __init__(self, target: str, types: Mapping[str, Any], services: Sequence[str], *,
                 kind: str, timeout: float, answer_timeout: float, watchdog: Watchdog,
                 hint: str = "") -> None:
        self.target = target
        self.types = dict(types)
        self.timeout = timeout
        self.answer_timeout = answer_timeout
        self.hint = hint
        self.clients: dict[str, Any] = {}
        super().__init__(kind, watchdog)
        try:
            self.wait_for(services)
        except BaseException:
            self.close()
            raise

    def wait_for(self, services: Sequence[str]) -> None:
        """Create clients of ``services`` of the target node and wait (``timeout``) until
        each has a server.

        Raises:
            NodeCallError: naming the node and the services that did not appear.
        """
        for name in services:
            if name not in self.clients:
                self.clients[name] = self.node.create_client(self.types[name],
                                                             f"{self.target}/{name}")
        names = ", ".join(f"{self.target}/{s}" for s in services)
        self.watchdog.step(f"the wait for {names}", self.timeout)
        deadline = time.monotonic() + self.timeout
        while True:
            missing = [s for s in services if not self.clients[s].service_is_ready()]
            if not missing:
                return
            if time.monotonic() >= deadline:
                raise NodeCallError(self._not_found(missing))
            time.sleep(POLL_S)

    def _not_found(self, missing: Sequence[str]) -> str:
        nodes = [full for full, _, _ in self.other_nodes()]
        services = ", ".join(f"{self.target}/{s}" for s in missing)
        if self.target in nodes:
            return (f"node {self.target} is in {domain_text()} but {services} did not "
                    f"appear within {self.timeout:g} s" + (f" ({self.hint})" if self.hint
                                                           else ""))
        seen = f"nodes seen: {', '.join(nodes)}" if nodes else "no nodes seen"
        return (f"node {self.target} not found in {domain_text()} (waited "
                f"{self.timeout:g} s for {services}; {seen})")

    def call(self, service: str, request: Any, *, resend: bool = True) -> Any:
        """Send ``request`` to ``<target>/<service>``; its answer within ``answer_timeout``.

        ``resend`` (read-only services): if no answer came within half the deadline, the
        request is sent once more and the first answer of either is taken (an answer lost
        by rmw_fastrtps, see the module docstring, does not cost the whole deadline).

        Raises:
            NodeCallError: no answer in time (naming the service), or the call failed.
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
                    raise NodeCallError(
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
            raise NodeCallError(f"{self.target}/{service} failed: {answered.exception()}")
        return answered.result()


# --------------------------------------------------------------------------------------
# the command line side
# --------------------------------------------------------------------------------------
SessionT = TypeVar("SessionT", bound=NodeSession)


def session(args: argparse.Namespace, factory: type[SessionT], kind: str,
            types: Mapping[str, Any], services: Sequence[str], *, hint: str = ""
            ) -> SessionT:
    """The session (``factory``: :class:`NodeSession` or a command's subclass) of a verb
    run by :func:`guarded` (``args.target``, ``--timeout``, ``--service-timeout``,
    ``args.watchdog``): its client node ``kind``, ``types`` and ``services`` as in
    :class:`NodeSession`."""
    return factory(args.target, types, services, kind=kind, timeout=args.timeout,
                   answer_timeout=args.service_timeout or args.timeout,
                   watchdog=args.watchdog, hint=hint)


def guarded(command: str) -> Callable[[Callable[[argparse.Namespace, TextIO], int]],
                                      Callable[[argparse.Namespace], int]]:
    """Decorator: run a verb of ``command`` (``redres param``) with fd 1 guarded (see
    :mod:`redres_cli.stdio`), under a :class:`Watchdog` (``args.watchdog``), the node name
    checked first (``args.target``, when the verb has ``node_name``); ``out`` for
    results."""
    def wrap(func: Callable[[argparse.Namespace, TextIO], int]
             ) -> Callable[[argparse.Namespace], int]:
        from redres_cli.stdio import real_stdout

        @functools.wraps(func)
        def run(args: argparse.Namespace) -> int:
            if getattr(args, "node_name", None) is not None:   # bad input before any ROS
                args.target = absolute_node_name(args.node_name)
            args.watchdog = Watchdog(command)
            try:
                with real_stdout() as out:
                    return int(func(args, out))
            finally:
                args.watchdog.stop()

        return run

    return wrap


def done(args: argparse.Namespace, code: int) -> int:
    """The verb's result is printed: a stop that hangs keeps ``code``."""
    args.watchdog.code = int(code)
    return int(code)


def add_common(p: argparse.ArgumentParser, *, node: bool = True) -> None:
    """``NODE`` (unless ``node`` is False), ``--timeout`` and ``--service-timeout``."""
    if node:
        p.add_argument("node_name", metavar="NODE", help="node name, e.g. /redres_controller")
    p.add_argument("--timeout", type=seconds, default=DEFAULT_TIMEOUT_S, metavar="S",
                   help="deadline of each wait: for the node's services to appear and for "
                   "each answer (default %(default)s s); on expiry exit 1 naming the node "
                   "and what did not answer")
    p.add_argument("--service-timeout", type=seconds, default=None, metavar="S",
                   help="deadline of each answer alone (default: --timeout)")
