"""Learner events as plain data, and replay: feed a logged sequence back, get the same run.

Replay is how a crashed server resumes a session, how analysis re-runs agents and how bugs
are reproduced; it must reproduce the logged run exactly.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

from agent.config import LearnerConfig
from agent.credit import FinishedStep
from agent.gridworld import Task
from agent.learner import Decision, Learner


@dataclass(frozen=True)
class Shown:
    step: int
    time: float
    kind: str = "shown"


@dataclass(frozen=True)
class KeyPress:
    seq: int
    value: float
    time: float
    step_on_screen: int
    kind: str = "press"


@dataclass(frozen=True)
class ActionDue:
    state: int
    now: float | None = None
    kind: str = "act"


@dataclass(frozen=True)
class RunEnded:
    time: float | None = None
    kind: str = "end"


LearnerEvent = Shown | KeyPress | ActionDue | RunEnded


def event_to_dict(event: LearnerEvent) -> dict[str, Any]:
    return dict(event.__dict__)


def event_from_dict(data: dict[str, Any]) -> LearnerEvent:
    kinds: dict[str, type[LearnerEvent]] = {
        "shown": Shown,
        "press": KeyPress,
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
    elif isinstance(event, KeyPress):
        learner.key_press(event.seq, event.value, event.time, event.step_on_screen)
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
