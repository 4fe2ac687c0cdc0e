"""The replay driver: a run's logged events fed back to a fresh engine reproduce the run
exactly. It is how a crashed or moved session resumes (``app.runs.rebuild``), how analysis
re-runs agents (heat maps) and how a run is audited; the translation from logged rows to
events lives here once.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import Any

from agent.credit import FinishedStep
from agent.engine import RunFinished, RunSpec, SessionEngine, StepTaken
from agent.events import EngineEvent, KeyPress, Shown, StepDue


def events_from_log(
    steps: Sequence[Mapping[str, Any]], presses: Sequence[Mapping[str, Any]]
) -> list[EngineEvent]:
    """A run's logged rows (``steps`` and ``feedback``, as mappings of their columns) as
    engine events, in the order the live driver applied them (their ``ordinal`` columns).
    Auto-repeats and presses after the run ended have no ordinal: the learner never saw them.
    """
    events: list[tuple[int, EngineEvent]] = []
    for s in steps:
        events.append((s["ordinal"], StepDue(s["participant_now"])))
        if s["shown_ordinal"] is not None and s["shown_time"] is not None:
            events.append((s["shown_ordinal"], Shown(s["index"], s["shown_time"])))
    for f in presses:
        if f["ordinal"] is not None:
            press = KeyPress(f["seq"], f["value"], f["participant_time"], f["step_on_screen"])
            events.append((f["ordinal"], press))
    events.sort(key=lambda e: e[0])
    return [e for _, e in events]


def replay_run(
    spec: RunSpec, seed: int, events: Iterable[EngineEvent]
) -> tuple[SessionEngine, list[StepTaken | RunFinished]]:
    """Feed a run's events back to a fresh engine, in order; return it and its outputs."""
    engine = SessionEngine(spec, seed)
    outputs = [out for event in events if (out := engine.apply(event)) is not None]
    return engine, outputs


def replay_log(
    run_spec: Mapping[str, Any],
    seed: int,
    steps: Sequence[Mapping[str, Any]],
    presses: Sequence[Mapping[str, Any]],
    end_time: float | None,
) -> tuple[SessionEngine, list[StepTaken | RunFinished]]:
    """A finished run replayed from its logged rows, ended as it ended (the outputs end with
    the ``RunFinished``)."""
    engine, outputs = replay_run(
        RunSpec.from_dict(dict(run_spec)), seed, events_from_log(steps, presses)
    )
    outputs.append(engine.end(end_time))
    return engine, outputs


def credits_of(outputs: Iterable[StepTaken | RunFinished]) -> dict[tuple[int, int], float]:
    """{(press seq, step): share} of every step finished in a replay's outputs."""
    finished: list[FinishedStep] = [f for out in outputs for f in out.finished]
    return {(seq, f.step): share for f in finished for seq, share in f.credits}
