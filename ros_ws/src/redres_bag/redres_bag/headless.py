"""The recording of a headless run with the ROS graph's topic contract.

A headless :class:`redres_core.sim.SimRun` is written as the very messages the ROS graph
publishes (docs/design.md), so that one analysis path serves both; that includes the
plant's final ``/diagnostics`` status (name ``redres_sim``) carrying the run's facts as
JSON under :data:`redres_core.verdict.FACTS_KEY`, from which every tool takes the verdict
(:mod:`redres_analysis.bagverdict`).
"""

from __future__ import annotations

import shutil
from collections.abc import Mapping
from pathlib import Path

from redres_bag.messages import clock, diagnostic_array, joint_state, parameter_event, reference
from redres_bag.paths import check_bag_target
from redres_bag.writer import BagWriter
from redres_core import __version__, topics
from redres_core.params import NODE_SIM, ParamValue, to_params_yaml
from redres_core.sim import SimRun
from redres_core.verdict import FACTS_KEY

#: ``hardware_id`` of every redres DiagnosticStatus (redres_ros.common.HARDWARE_ID)
HARDWARE_ID = "redres"
#: DiagnosticStatus levels
_OK, _WARN, _ERROR = 0, 1, 2


def custom_data(params: Mapping[str, ParamValue], scenario: str,
                source: str) -> dict[str, str]:
    """The ``custom_data`` of a redres bag (docs/design.md)."""
    return {
        topics.META_PARAMS: to_params_yaml(params),
        topics.META_SCENARIO: scenario,
        topics.META_SOURCE: source,
        topics.META_VERSION: __version__,
    }


def final_status(run: SimRun) -> tuple[int, str, str, dict[str, str]]:
    """The plant's final ``/diagnostics`` status of a headless run, as
    :func:`redres_bag.messages.diagnostic_array` takes it: ``(level, name, message,
    values)`` with ``values[FACTS_KEY] = run.facts.to_json()``."""
    f = run.facts
    if f.diverged:
        level, message = _ERROR, f"diverged: {f.diverged_reason}"
    elif f.interrupted:
        level, message = _WARN, "stopped by a signal before the end of the run"
    else:
        level, message = _OK, f"run complete: {f.steps_done} steps"
    t_end = int(run.t_ns[-1]) if len(run.t_ns) else 0
    values = {"state": "finished" if f.complete else "stopped", "mode": f.mode,
              "step": str(f.steps_done), "t_ns": str(t_end),
              "last_step": str(f.steps_planned), "reason": message,
              FACTS_KEY: f.to_json()}
    return level, NODE_SIM, message, values


def write_sim_bag(run: SimRun, path: Path, *, scenario: str) -> Path:
    """Write a headless run as a bag at ``path`` (via ``<path>.partial``, renamed at the end).

    Nothing is left under ``path`` if writing fails.
    """
    check_bag_target(path)
    staging = path.with_name(f".{path.name}.partial")
    if staging.exists():
        shutil.rmtree(staging)
    staging.mkdir()
    tmp = staging / path.name      # the mcap file is named after the final folder name
    joints = run.joint_names
    fields = list(topics.CONTROLLER_STATE_FIELDS)
    zeros = [0.0] * len(fields)
    damping = bool(run.params["damping"])
    gravity = bool(run.params["gravity"])
    robust = run.params["pinv"] == "robust"
    changes = list(run.changes)
    try:
        with BagWriter(tmp, custom_data=custom_data(run.params, scenario, "sim"),
                             flush_interval_s=None) as writer:
            for topic in topics.STEP_TOPICS + (topics.PARAMETER_EVENTS, topics.DIAGNOSTICS):
                writer.add_topic(topic, topics.TOPIC_TYPES[topic])
            for i in range(len(run.t_ns)):
                t = int(run.t_ns[i])
                while changes and changes[0].t_ns <= t:
                    change = changes.pop(0)
                    writer.write(topics.PARAMETER_EVENTS, t, parameter_event(
                        t, "/redres_controller", {change.name: change.value}))
                    if change.name == "damping":
                        damping = bool(change.value)
                    elif change.name == "pinv":
                        robust = change.value == "robust"
                writer.write(topics.CLOCK, t, clock(t))
                writer.write(topics.JOINT_STATES, t, joint_state(
                    t, joints, run.q[i], run.v[i], run.applied[i]))
                writer.write(topics.REFERENCE, t, reference(
                    t, run.rd[i], run.rd_dot[i], run.rd_ddot[i], float(run.s[i]),
                    float(run.sdot[i])))
                writer.write(topics.TORQUE, t, joint_state(
                    t, joints, run.q[i], run.v[i], run.tau[i]))
                values = topics.controller_state_values(
                    k=run.k[i], cond=run.cond[i], task_error=run.task_error[i], r=run.r[i],
                    rdd_cmd=run.rdd_cmd[i], damping=damping, gravity=gravity,
                    robust=robust, saturated=bool(run.saturated[i]))
                writer.write(topics.CONTROLLER_STATE, t, joint_state(
                    t, fields, values, zeros, zeros))
            t_end = int(run.t_ns[-1]) if len(run.t_ns) else 0
            writer.write(topics.DIAGNOSTICS, t_end, diagnostic_array(
                t_end, [final_status(run)], hardware_id=HARDWARE_ID))
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    tmp.rename(path)
    staging.rmdir()
    return path
