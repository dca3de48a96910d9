"""``redres lifecycle get|set|list|nodes``: a thin client of a node's lifecycle services.

It talks to the standard lifecycle_msgs services of a managed node (``<node>/get_state``,
``change_state``, ``get_available_transitions``, ``get_transition_graph``), so it drives
any rclpy or rclcpp lifecycle node, and ``ros2 lifecycle ...`` works the same on the redres
nodes. Output follows ``ros2 lifecycle``: ``inactive [2]`` (label and id), ``Transitioning
successful``; one line ``Transitioning failed: ...`` on stderr naming the node and the
transition otherwise.

A transition is given by label (``configure``, ``cleanup``, ``activate``, ``deactivate``,
``shutdown``) or by id (``3``), and is looked up among the node's available transitions as
``ros2 lifecycle set`` does (so ``shutdown`` is 5, 6 or 7 by the node's state).

Exit codes (:class:`redres_core.errors.ExitCode`): 0 done; 2 bad input: a malformed node
name or timeout, a label that is no transition, a transition the node's present state does
not offer (``configure`` when active: nothing was attempted); 1 the node did not answer
(not found, or a service that did not answer within ``--timeout``, named in the one error
line), or the transition was attempted and failed (its callback did not succeed; the line
says the state the node is in now).

Deadlines, discovery and the watchdog are ``redres param``'s (:mod:`redres_cli.nodeclient`,
one body): only the services the verb needs are waited for; ``--timeout S`` (default 5 s)
bounds the wait for them and each answer.

Lost answers: ``change_state`` is sent once only (a second configure would be refused, and
logged by the node, after the first succeeded). Without an answer, ``get_state`` tells
whether the node reached the transition's goal: then it is reported done (exit 0, a
warning), else exit 1 saying the state ``get_state`` shows.

``redres lifecycle nodes`` looks at the graph for ``--spin-time S`` (default 5 s: a node
past its start-up announces itself every 3 s with Fast DDS) and prints the nodes that offer
``<node>/get_state`` of type lifecycle_msgs/srv/GetState, as ``ros2 lifecycle nodes``.
"""

from __future__ import annotations

import argparse
import sys
import time
from typing import Any, TextIO

from redres_cli.nodeclient import (
    DEFAULT_TIMEOUT_S,
    POLL_S,
    NodeCallError,
    NodeInputError,
    NodeSession,
    RosClient,
    add_common,
    done,
    guarded,
    seconds,
    session,
)
from redres_core.errors import ExitCode

#: this command's name in its error lines
COMMAND = "redres lifecycle"
#: the client node's kind (:data:`redres_cli.nodeclient.CLIENT_KINDS`)
KIND = "lifecycle"
#: the labels of the standard state machine's transitions a user triggers
LABELS = ("configure", "cleanup", "activate", "deactivate", "shutdown")
#: transition id -> the primary state id it ends in when it succeeds (lifecycle_msgs
#: Transition.TRANSITION_*, State.PRIMARY_STATE_*): what get_state shows after a lost answer
GOAL = {1: 2, 2: 1, 3: 3, 4: 2, 5: 4, 6: 4, 7: 4}
#: ends the line of a node that is in the graph without the lifecycle services
HINT = "is it a lifecycle node?"
#: the type of ``<node>/get_state`` that makes a lifecycle node (``nodes``)
GET_STATE_TYPE = "lifecycle_msgs/srv/GetState"


def parse_transition(text: str) -> str | int:
    """A label of :data:`LABELS` or a transition id (0-255, lifecycle_msgs' uint8).

    Raises:
        NodeInputError: neither (exit 2), before any ROS.
    """
    word = text.strip()
    if word in LABELS:
        return word
    if word.isdigit() and int(word) <= 255:
        return int(word)
    raise NodeInputError(f"unknown transition '{text}': one of {', '.join(LABELS)}, or a "
                         f"transition id (e.g. 1 for configure)")


def _service_types() -> dict[str, Any]:
    from lifecycle_msgs.srv import ChangeState, GetAvailableTransitions, GetState

    return {"get_state": GetState, "change_state": ChangeState,
            "get_available_transitions": GetAvailableTransitions,
            "get_transition_graph": GetAvailableTransitions}


def _session(args: argparse.Namespace, services: list[str]) -> NodeSession:
    return session(args, NodeSession, KIND, _service_types(), services, hint=HINT)


def _state_text(state: Any) -> str:
    """``inactive [2]`` (a lifecycle_msgs/State)."""
    return f"{state.label} [{state.id}]"


def _get_state(s: NodeSession) -> Any:
    from lifecycle_msgs.srv import GetState

    return s.call("get_state", GetState.Request()).current_state


def _transitions(s: NodeSession, service: str = "get_available_transitions") -> list[Any]:
    """The node's TransitionDescriptions: those of its present state (or its whole graph,
    ``get_transition_graph``)."""
    from lifecycle_msgs.srv import GetAvailableTransitions

    return list(s.call(service, GetAvailableTransitions.Request()).available_transitions)


def _match(want: str | int, available: list[Any]) -> Any:
    """The available Transition of label or id ``want`` (None if the state offers none)."""
    for d in available:
        if (d.transition.label if isinstance(want, str) else int(d.transition.id)) == want:
            return d.transition
    return None


def cmd_get(args: argparse.Namespace, out: TextIO = sys.stdout) -> int:
    """``redres lifecycle get NODE``: ``unconfigured [1]``."""
    with _session(args, ["get_state"]) as s:
        print(_state_text(_get_state(s)), file=out)
        return done(args, ExitCode.OK)


def cmd_list(args: argparse.Namespace, out: TextIO = sys.stdout) -> int:
    """``redres lifecycle list NODE [--all]``: the transitions, as ``ros2 lifecycle list``."""
    service = "get_transition_graph" if args.all else "get_available_transitions"
    with _session(args, [service]) as s:
        for d in _transitions(s, service):
            print(f"- {d.transition.label} [{d.transition.id}]", file=out)
            print(f"\tStart: {d.start_state.label}", file=out)
            print(f"\tGoal: {d.goal_state.label}", file=out)
        return done(args, ExitCode.OK)


def cmd_set(args: argparse.Namespace, out: TextIO = sys.stdout) -> int:
    """``redres lifecycle set NODE TRANSITION``."""
    from lifecycle_msgs.msg import Transition
    from lifecycle_msgs.srv import ChangeState

    want = parse_transition(args.transition)
    with _session(args, ["get_available_transitions", "change_state", "get_state"]) as s:
        available = _transitions(s)
        chosen = _match(want, available)
        if chosen is None:
            offered = ", ".join(f"{d.transition.label} [{d.transition.id}]"
                                for d in available) or "none"
            state = available[0].start_state if available else _get_state(s)
            print(f"Transitioning failed: {s.target} in state {_state_text(state)} does not "
                  f"offer transition '{args.transition}' (available: {offered})",
                  file=sys.stderr)
            return done(args, ExitCode.USAGE)
        name = f"'{chosen.label}' [{chosen.id}]"
        request = ChangeState.Request(transition=Transition(id=chosen.id, label=chosen.label))
        try:
            response = s.call("change_state", request, resend=False)
        except NodeCallError as err:
            state = _reached(s, int(chosen.id), err)
            print("Transitioning successful", file=out)
            print(f"{COMMAND}: warning: the answer of {s.target}/change_state was lost; "
                  f"{s.target}/get_state shows {_state_text(state)}", file=sys.stderr)
            return done(args, ExitCode.OK)
        if response.success:
            print("Transitioning successful", file=out)
            return done(args, ExitCode.OK)
        try:
            now = f"it is now in state {_state_text(_get_state(s))}"
        except NodeCallError as err:
            now = f"its state is unknown ({err})"
        print(f"Transitioning failed: {s.target} did not complete transition {name} "
              f"(its callback did not succeed); {now}", file=sys.stderr)
        return done(args, ExitCode.FAILURE)


def _reached(s: NodeSession, transition_id: int, lost: NodeCallError) -> Any:
    """After a change_state without an answer: the node's state if it is the transition's
    goal (asked once with get_state); else raise the error, saying what get_state shows."""
    try:
        state = _get_state(s)
    except NodeCallError as err:
        raise NodeCallError(f"{lost}; asking {s.target}/get_state failed too: {err}") from lost
    if GOAL.get(transition_id) == int(state.id):
        return state
    raise NodeCallError(f"{lost}; {s.target}/get_state shows {_state_text(state)}, not the "
                        f"transition's goal") from lost


def cmd_nodes(args: argparse.Namespace, out: TextIO = sys.stdout) -> int:
    """``redres lifecycle nodes``: the nodes with lifecycle services seen in
    ``--spin-time``."""
    from rclpy.node import NodeNameNonExistentError

    with RosClient(KIND, args.watchdog) as ros:
        args.watchdog.step("the look at the graph", args.spin_time)
        until = time.monotonic() + args.spin_time
        while time.monotonic() < until:   # the graph cache fills from DDS's own threads
            time.sleep(min(POLL_S * 10, max(0.0, until - time.monotonic())))
        found = []
        for full, name, namespace in ros.other_nodes():
            try:
                services = ros.node.get_service_names_and_types_by_node(name, namespace)
            except NodeNameNonExistentError:
                continue    # left the graph meanwhile
            if any(srv == f"{full}/get_state" and GET_STATE_TYPE in types
                   for srv, types in services):
                found.append(full)
        for full in found:
            print(full, file=out)
        return done(args, ExitCode.OK)


def add(sub: Any) -> None:
    """Add ``redres lifecycle`` and its verbs."""
    p = sub.add_parser("lifecycle", help="get or change a lifecycle node's state",
                       description="Talk to a running lifecycle node's services (like "
                       "'ros2 lifecycle'). The node is looked up in the current "
                       "ROS_DOMAIN_ID. Exit 0 done, 2 bad input (a transition the node's "
                       "state does not offer included), 1 the node did not answer within "
                       "--timeout or the transition failed.")
    verbs = p.add_subparsers(dest="verb", required=True, metavar="VERB")

    g = verbs.add_parser("get", help="print the node's state (label [id])")
    add_common(g)
    g.set_defaults(func=guarded(COMMAND)(cmd_get))

    s = verbs.add_parser("set", help="trigger a transition",
                         description="Trigger a transition by label (configure, cleanup, "
                         "activate, deactivate, shutdown) or id, among those the node's "
                         "present state offers.")
    add_common(s)
    s.add_argument("transition", metavar="TRANSITION")
    s.set_defaults(func=guarded(COMMAND)(cmd_set))

    lst = verbs.add_parser("list", help="list the transitions the node offers now")
    add_common(lst)
    lst.add_argument("-a", "--all", action="store_true",
                     help="the whole transition graph, not only the present state's")
    lst.set_defaults(func=guarded(COMMAND)(cmd_list))

    n = verbs.add_parser("nodes", help="list the nodes with lifecycle services")
    n.add_argument("--spin-time", type=seconds, default=DEFAULT_TIMEOUT_S, metavar="S",
                   help="how long to look at the graph (default %(default)s s; a node past "
                   "its start-up announces itself every 3 s)")
    n.set_defaults(func=guarded(COMMAND)(cmd_nodes))
