"""The replay driver: a run's logged events fed back to a fresh engine reproduce the run
exactly. It is how a crashed or moved session resumes (``app.live.runs.rebuild``), how analysis
re-runs agents (heat maps) and how a run is audited; the translation from logged rows to
events lives here once.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Iterable, Iterator, Mapping, Sequence
from typing import TYPE_CHECKING, Any

from agent.credit import FinishedStep
from agent.engine import LearnerEngine, RunFinished, RunSpec, StepTaken
from agent.events import EngineEvent, Paused, Press, Resumed, Shown, StepDue
from agent.features import FloatArray

if TYPE_CHECKING:
    from agent.gridworld import Task
    from agent.learner import Learner


def events_from_log(
    steps: Sequence[Mapping[str, Any]],
    presses: Sequence[Mapping[str, Any]],
    pauses: Sequence[Mapping[str, Any]] = (),
) -> list[EngineEvent]:
    """A run's logged rows (``steps`` and ``presses``, as mappings of their columns) as
    engine events, in the order the live driver applied them (their ``ordinal`` columns).
    Auto-repeats and presses after the run ended have no ordinal: the learner never saw them.

    ``pauses``: the run's ``pause`` and ``resume`` session events (``kind``, ``server_time``,
    ``participant_time``), in the order they happened. They carry no ordinal; no step is
    chosen while a run is paused, so each goes after the last step chosen before it (by the
    server's clock), which is all the engine needs of its place.
    """
    events: list[tuple[float, int, EngineEvent]] = []
    for s in steps:
        events.append((s["ordinal"], 0, StepDue(s["participant_now"])))
        if s["shown_ordinal"] is not None and s["shown_time"] is not None:
            events.append((s["shown_ordinal"], 0, Shown(s["index"], s["shown_time"])))
    for f in presses:
        if f["ordinal"] is not None:
            press = Press(f["seq"], f["value"], f["participant_time"], f["step_on_screen"])
            events.append((f["ordinal"], 0, press))
    chosen = sorted((s["server_time"], s["ordinal"]) for s in steps)
    for number, p in enumerate(pauses, start=1):
        before = bisect.bisect_right(chosen, (p["server_time"], math.inf))
        after_ordinal = chosen[before - 1][1] if before else -1
        kind = Paused if p["kind"] == "pause" else Resumed
        events.append((after_ordinal + 0.5, number, kind(p.get("participant_time"))))
    events.sort(key=lambda e: (e[0], e[1]))
    return _steps_before_pauses([e for _, _, e in events])


def drive_logged_moves(
    task: Task,
    learners: Sequence[Learner],
    steps: Sequence[Mapping[str, Any]],
    presses: Sequence[Mapping[str, Any]],
) -> Iterator[tuple[int, int]]:
    """Put ``learners`` through a logged run: each step forced to the logged move from the
    logged cell, with the run's reports and presses in the order the live driver applied
    them. Yields ``(state, action)`` after each step is taken, so that the caller can look
    at the learners then (analysis: heat maps, a target behaviour's agreement)."""
    by_index = {s["index"]: s for s in steps}
    taken = 0
    for event in events_from_log(steps, presses):
        if isinstance(event, StepDue):
            logged = by_index[taken]
            state = task.state_of((logged["x"], logged["y"]))
            for learner in learners:
                learner.act(state, event.now, forced=logged["action"])
            taken += 1
            yield state, logged["action"]
        elif isinstance(event, Shown):
            for learner in learners:
                learner.step_shown(event.step, event.time)
        elif isinstance(event, Press):
            for learner in learners:
                learner.press(event.seq, event.value, event.time, event.step_on_screen)


def _steps_before_pauses(events: list[EngineEvent]) -> list[EngineEvent]:
    """No step is chosen while a run is paused, so a step placed after a pause was chosen
    before it (its row stamped later, once planned): the pause goes after that step. A
    pause changes nothing else the engine does, so it may move later among other events."""
    ordered: list[EngineEvent] = []
    pause: Paused | None = None
    for event in events:
        if isinstance(event, Paused):
            pause = pause or event
            continue
        if pause is not None and isinstance(event, Resumed):
            ordered.append(pause)
            pause = None
        ordered.append(event)
        if pause is not None and isinstance(event, StepDue):
            ordered.append(pause)
            pause = None
    if pause is not None:
        ordered.append(pause)
    return ordered


def replay_run(
    spec: RunSpec, seed: int, events: Iterable[EngineEvent]
) -> tuple[LearnerEngine, list[StepTaken | RunFinished]]:
    """Feed a run's events back to a fresh engine, in order; return it and its outputs."""
    engine = LearnerEngine(spec, seed)
    outputs = [out for event in events if (out := engine.apply(event)) is not None]
    return engine, outputs


def replay_frames(
    spec: RunSpec, seed: int, events: Iterable[EngineEvent]
) -> Iterator[tuple[StepTaken, FloatArray, FloatArray]]:
    """A run replayed step by step, as it is played back: each step taken, with the
    learner's Ĥ (states × actions) and its state values as they were when it took it."""
    engine = LearnerEngine(spec, seed)
    for event in events:
        out = engine.apply(event)
        if isinstance(out, StepTaken):
            learner = engine.learner
            yield out, learner.H.copy(), learner.state_values().copy()


def replay_log(
    run_spec: Mapping[str, Any],
    seed: int,
    steps: Sequence[Mapping[str, Any]],
    presses: Sequence[Mapping[str, Any]],
    end_time: float | None,
    pauses: Sequence[Mapping[str, Any]] = (),
) -> tuple[LearnerEngine, list[StepTaken | RunFinished]]:
    """A finished run replayed from its logged rows, ended as it ended (the outputs end with
    the ``RunFinished``)."""
    engine, outputs = replay_run(
        RunSpec.from_dict(dict(run_spec)), seed, events_from_log(steps, presses, pauses)
    )
    outputs.append(engine.end(end_time))
    return engine, outputs


def credits_of(outputs: Iterable[StepTaken | RunFinished]) -> dict[tuple[int, int], float]:
    """{(press seq, step): share} of every step finished in a replay's outputs."""
    finished: list[FinishedStep] = [f for out in outputs for f in out.finished]
    return {(seq, f.step): share for f in finished for seq, share in f.credits}
