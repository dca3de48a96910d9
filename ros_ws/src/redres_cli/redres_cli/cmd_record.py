"""``redres record [--out DIR] [--timeout S] [--scenario NAME]``: record a graph started by
hand (the three nodes with ``--ros-args --params-file``) into a bag that ``redres analyze``
reads like a launch's (:mod:`redres_recorder.byhand`).

Recipe (README): start it, start the three nodes (unconfigured lifecycle nodes),
configure them (``redres lifecycle set /redres_sim configure`` ...); once it says their
topics are up, activate the trajectory node, the controller, then the plant, whose
activation starts the run. It ends when the plant reports the end of its run (or on
SIGINT, or at ``--timeout``) and prints the bag's path on stdout.

Exit codes (:class:`redres_core.errors.ExitCode`): the run's verdict (0 ok, 1 incomplete,
3 diverged, 4 untrue) once the run ended and the parameters are in the bag; 1 the
parameters of a node could not be fetched, the recorder failed or the timeout came first;
2 bad input (the bag exists); 130 SIGINT.
"""

from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path
from typing import Any

from redres_core.errors import ExitCode


def cmd_record(args: argparse.Namespace) -> int:
    """Record until the run ended; print the bag path; exit with the run's verdict."""
    from redres_bag import check_bag_target, default_bag_path
    from redres_recorder.byhand import record

    bag = Path(args.out) if args.out else default_bag_path(args.scenario)
    check_bag_target(bag)
    if args.timeout is not None and not args.timeout > 0:
        print("redres record: error: --timeout must be > 0", file=sys.stderr)
        return int(ExitCode.USAGE)
    signals = {"n": 0}

    def on_signal(_signum: int, _frame: Any) -> None:
        signals["n"] += 1

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        result = record(bag, scenario=args.scenario, timeout=args.timeout,
                        stop=lambda: signals["n"],
                        ready=lambda: print(f"redres record: recording into {bag}; "
                                            "waiting for the run's end", file=sys.stderr,
                                            flush=True),
                        topics_up=lambda: print("redres record: every step topic has its "
                                                "publisher (the nodes are configured); "
                                                "activate them", file=sys.stderr,
                                                flush=True))
    finally:
        for s, handler in old.items():
            signal.signal(s, handler)
    print(str(result.bag), flush=True)
    error = result.report.get("error")
    if error:
        print(f"redres record: error: the recorder failed: {error}; bag {bag}",
              file=sys.stderr)
        return int(ExitCode.FAILURE)
    if not result.params_stored:
        missing = ", ".join(f"/{n}" for n in result.missing) or "the nodes"
        print(f"redres record: error: parameters of {missing} not fetched; bag {bag} "
              "has no redres.params", file=sys.stderr)
    if result.stopped:
        print("redres record: interrupted", file=sys.stderr)
        return int(ExitCode.INTERRUPTED)
    if result.timed_out:
        print(f"redres record: error: no end of run within {args.timeout:g} s; bag {bag}",
              file=sys.stderr)
        return int(ExitCode.FAILURE)
    if not result.params_stored:
        return int(ExitCode.FAILURE)
    # the one bag -> facts -> verdict path, as the launcher's
    from redres_analysis.bagverdict import verdict_of_bag
    from redres_bag import read_bag

    verdict = verdict_of_bag(read_bag(bag))[1]
    if not verdict.ok:
        print(f"redres record: {verdict.outcome}: {verdict.reason}", file=sys.stderr)
    return int(verdict.exit_code)


def add(sub: Any) -> None:
    p = sub.add_parser("record", help="record a graph started by hand into a bag",
                       description="Record the redres topics and /rosout of nodes started "
                       "by hand, with their parameters (fetched through their parameter "
                       "services), until the plant reports the end of its run.")
    p.add_argument("--out", help="bag folder to create (default bags/<time>_<scenario>)")
    p.add_argument("--timeout", type=float, metavar="S",
                   help="give up after S seconds of wall time (default: wait)")
    p.add_argument("--scenario", default="by_hand",
                   help="scenario name stored in the bag (default by_hand)")
    p.set_defaults(func=cmd_record)
