"""The simulation driver: the run's engine on a virtual clock with a simulated trainer.

The trainer sees exactly what a participant would: each step drawn a few milliseconds after
it is due, then presses at simulated times. Events reach the engine in the order a live
server would apply them: presses made before a step is due are delivered before that step.
Steps follow the study's timing (``agent.timing``: a move into the water or the pit stays on
screen 2.6 s). A 450-step session costs milliseconds; nothing sleeps.
"""

from __future__ import annotations

import bisect
import heapq
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from agent.engine import LearnerEngine, RunFinished, RunSpec, StepTaken
from agent.events import EngineEvent, Paused, Press, Resumed, RunEnded, Shown, StepDue
from agent.timing import EPISODE_END_PAUSE_S, STEP_S, StudyClock, seconds_to_next_step
from agent.trainers import SeenStep, SimulatedTrainer, TrainerProfile

DISPLAY_LATENCY = (0.004, 0.030)
"""Seconds from a step being due to the frame that shows it (network + one frame)."""


@dataclass(frozen=True)
class Leave:
    """The simulated participant leaves the page (hides it) ``after`` seconds into step
    ``step``'s time on screen, and comes back ``away`` seconds later. As the live server does,
    the run pauses meanwhile and the step on screen gets its interval afresh at the return;
    a hidden page takes no key presses."""

    step: int
    after: float
    away: float


@dataclass
class SimulatedSession:
    """A finished simulated run: the engine, its events in applied order, its outputs."""

    engine: LearnerEngine
    profile: TrainerProfile
    events: list[EngineEvent] = field(default_factory=list)
    steps: list[StepTaken] = field(default_factory=list)
    finished: RunFinished | None = None
    start_time: float = 0.0
    end_time: float = 0.0
    step_s: float = STEP_S
    pause_s: float = EPISODE_END_PAUSE_S
    """The clock the run was driven at (``agent.timing``)."""


def simulate_session(
    spec: RunSpec,
    engine_seed: int,
    profile: TrainerProfile,
    trainer_rng: np.random.Generator,
    *,
    step_s: float | None = None,
    pause_s: float | None = None,
    start_time: float = 0.0,
    leaves: Sequence[Leave] = (),
) -> SimulatedSession:
    """A run driven at ``step_s`` and ``pause_s`` (the spec's own clock where not given: the
    learner counts its sweeps and the episode ends' lost presses from that clock too)."""
    clock = StudyClock(
        spec.timing.step_s if step_s is None else step_s,
        spec.timing.episode_end_pause_s if pause_s is None else pause_s,
    )
    spec = replace(spec, timing=clock)
    step_s, pause_s = clock.step_s, clock.episode_end_pause_s
    engine = LearnerEngine(spec, engine_seed)
    leave_after = {leave.step: leave for leave in leaves}
    trainer = SimulatedTrainer(engine.task, profile, trainer_rng)
    session = SimulatedSession(
        engine, profile, start_time=start_time, step_s=step_s, pause_s=pause_s
    )
    pending: list[tuple[float, int, float]] = []  # (time, seq, value)
    shown_times: list[float] = []
    seq = 0

    def apply(event: EngineEvent) -> None:
        session.events.append(event)
        engine.apply(event)

    def deliver_until(time: float) -> None:
        while pending and pending[0][0] < time:
            t, number, value = heapq.heappop(pending)
            on_screen = bisect.bisect_right(shown_times, t) - 1
            apply(Press(number, value, t, on_screen))

    now = start_time
    while engine.end_reason is None:
        deliver_until(now)
        session.events.append(StepDue(now))
        step = engine.step_due(now)
        session.steps.append(step)
        shown = now + float(trainer_rng.uniform(*DISPLAY_LATENCY))
        shown_times.append(shown)
        apply(Shown(step.step, shown))
        seen = SeenStep(step.step, step.cell, step.next_cell, step.action, step.goal, step.pit)
        for t, value in trainer.react(seen, shown):
            seq += 1
            heapq.heappush(pending, (t, seq, value))
        interval = seconds_to_next_step(step.goal or step.pit, step_s, pause_s)
        leave = leave_after.get(step.step)
        if leave is None or engine.end_reason is not None:
            now += interval
            continue
        away_from = shown + leave.after
        if away_from >= now + interval:
            raise ValueError(f"step {step.step} is on screen {interval} s, less than {leave}")
        deliver_until(away_from)
        apply(Paused(away_from))
        back = away_from + leave.away
        while pending and pending[0][0] < back:  # pressed on a hidden page: never sent
            heapq.heappop(pending)
        apply(Resumed(back))
        now = back + interval
    deliver_until(now)  # the last step stays on screen for its interval
    session.events.append(RunEnded(now))
    session.finished = engine.end(now)
    session.end_time = now
    return session
