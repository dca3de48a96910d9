"""The one bag -> verdict path (:mod:`redres_analysis.bagverdict`) on hand-made counts."""

from __future__ import annotations

from redres_core.verdict import RunFacts


def _facts(**kw: object) -> RunFacts:
    base: dict[str, object] = {"mode": "lockstep", "steps_planned": 4, "steps_done": 4,
                               "complete": True, "max_task_error": 1e-5}
    base.update(kw)
    return RunFacts(**base)  # type: ignore[arg-type]


def test_a_bag_short_of_one_message_is_incomplete() -> None:
    """The one bag -> verdict path counts a bag's step messages against the facts (a
    record whose recorder stopped before the backlog arrived)."""
    from types import SimpleNamespace

    from redres_analysis.bagverdict import missing_messages

    facts = _facts(steps_done=4)
    full = {t: 5 for t in ("/clock", "/joint_states", "/redres/reference",
                           "/redres/torque", "/redres/controller_state")}
    assert missing_messages(SimpleNamespace(counts=full), facts) == {}  # type: ignore[arg-type]
    short = {**full, "/redres/controller_state": 4, "/redres/torque": 2}
    assert missing_messages(SimpleNamespace(counts=short), facts) == \
        {"/redres/torque": 3, "/redres/controller_state": 1}  # type: ignore[arg-type]
    assert missing_messages(SimpleNamespace(counts={**full, "/clock": 9}), facts) == {}  # type: ignore[arg-type]
