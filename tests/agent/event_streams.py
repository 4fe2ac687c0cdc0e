"""The learner on its own, fed events directly (the drivers go through the engine):
random but realistic event sequences with a noisy browser clock and a noisy trainer, and
replay at the learner's level."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from agent.config import LearnerConfig
from agent.credit import FinishedStep
from agent.events import Press, RunEnded, Shown
from agent.gridworld import Task
from agent.learner import Decision, Learner


@dataclass(frozen=True)
class ActionDue:
    state: int
    now: float | None = None
    kind: str = "act"


LearnerEvent = Shown | Press | ActionDue | RunEnded


def event_to_dict(event: LearnerEvent) -> dict[str, Any]:
    return dict(event.__dict__)


def event_from_dict(data: dict[str, Any]) -> LearnerEvent:
    kinds: dict[str, type[LearnerEvent]] = {
        "shown": Shown,
        "press": Press,
        "act": ActionDue,
        "end": RunEnded,
    }
    kind = data.get("kind")
    if kind not in kinds:
        raise ValueError(f"unknown learner event kind {kind!r}")
    return kinds[kind](**data)


@dataclass
class Transcript:
    """Everything a learner produced while fed a sequence of events."""

    decisions: list[Decision] = field(default_factory=list)
    finished: list[FinishedStep] = field(default_factory=list)


def apply(learner: Learner, event: LearnerEvent, transcript: Transcript) -> None:
    if isinstance(event, Shown):
        learner.step_shown(event.step, event.time)
    elif isinstance(event, Press):
        learner.press(event.seq, event.value, event.time, event.step_on_screen)
    elif isinstance(event, ActionDue):
        decision = learner.act(event.state, event.now)
        transcript.decisions.append(decision)
        transcript.finished.extend(decision.finished)
    else:
        transcript.finished.extend(learner.finish(event.time))


def replay(
    task: Task,
    config: LearnerConfig,
    seed: int,
    events: Iterable[LearnerEvent],
    learner: Learner | None = None,
) -> tuple[Learner, Transcript]:
    """Feed ``events`` to a new learner (or continue ``learner``); return it and its outputs."""
    agent = learner if learner is not None else Learner(task, config, seed)
    transcript = Transcript()
    for event in events:
        apply(agent, event, transcript)
    return agent, transcript


def drive(
    learner: Learner, task: Task, steps: int, seed: int
) -> tuple[list[LearnerEvent], Transcript]:
    """Run ``learner`` for ``steps`` steps on a jittery schedule with pauses, late and
    reordered presses and missing "shown" reports; return the events fed and the outputs."""
    rng = np.random.default_rng(seed)
    events: list[LearnerEvent] = []
    transcript = Transcript()
    held: list[LearnerEvent] = []  # messages delayed past later ones
    state, now, seq = task.start, 10.0, 0

    def feed(event: LearnerEvent) -> None:
        events.append(event)
        apply(learner, event, transcript)

    for step in range(steps):
        feed(ActionDue(state, now if rng.random() < 0.9 else None))
        decision = transcript.decisions[-1]
        shown_at = now + float(rng.uniform(0.005, 0.05))
        shown = Shown(step, shown_at)
        if rng.random() < 0.1:
            held.append(shown)  # arrives after the presses it explains
        elif rng.random() > 0.02:
            feed(shown)  # 2 % are never reported
        duration = 0.8 if rng.random() > 0.03 else float(rng.uniform(2.0, 6.0))  # a pause
        for _ in range(int(rng.poisson(0.7))):
            seq += 1
            value = 1.0 if rng.random() < 0.7 else -1.0
            press = Press(seq, value, shown_at + float(rng.uniform(0.0, duration)), step)
            if rng.random() < 0.15:
                held.append(press)
            else:
                feed(press)
        if held and rng.random() < 0.5:
            for event in rng.permutation(np.array(held, dtype=object)):
                feed(event)
            held.clear()
        state = task.position_after(state, decision.action)
        now += duration
    for event in held:
        feed(event)
    feed(RunEnded(now))
    return events, transcript
