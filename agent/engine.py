"""The run engine: one participant's run as a pure object that turns events into events.

It holds the task, the learner, the stop rule and the step counter. It reads no clock and
touches no socket or database: the live driver (wall clock + websocket), the simulation
driver (virtual clock + simulated trainer) and the replay driver (a logged run) all feed it
the same events and record what it returns through the same recorder.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Protocol

from agent.config import LearnerConfig
from agent.credit import FinishedStep
from agent.events import EngineEvent, Paused, Press, Resumed, Shown, StepDue
from agent.gridworld import Cell, Task, TaskSpec, make_task
from agent.learner import Learner
from agent.stored import CONTROL_MAX_STEPS, control_spec
from agent.timing import StudyClock

END_GOALS = "goals"
END_STEPS = "steps"


@dataclass(frozen=True)
class StopRule:
    """A run ends after ``max_steps`` steps or, if set, once the water was reached
    ``max_goals`` times (``None``: goals keep counting until the last step)."""

    max_steps: int = 450
    max_goals: int | None = 10

    def reason(self, steps: int, goals: int) -> str | None:
        if self.max_goals is not None and goals >= self.max_goals:
            return END_GOALS
        if steps >= self.max_steps:
            return END_STEPS
        return None

    def to_dict(self) -> dict[str, Any]:
        return {"max_steps": self.max_steps, "max_goals": self.max_goals}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> StopRule:
        goals = data.get("max_goals")
        return cls(int(data["max_steps"]), None if goals is None else int(goals))


@dataclass(frozen=True)
class RunSpec:
    """Everything that defines a run: task variant, learner, stop rule and the schedule it
    is driven at (the learner counts value iteration's sweeps and the episode end's lost
    presses from it)."""

    task: TaskSpec = field(default_factory=TaskSpec)
    learner: LearnerConfig = field(default_factory=LearnerConfig)
    stop: StopRule = field(default_factory=StopRule)
    timing: StudyClock = field(default_factory=StudyClock)

    def to_dict(self) -> dict[str, Any]:
        return {
            "task": self.task.to_dict(),
            "learner": self.learner.to_dict(),
            "stop": self.stop.to_dict(),
            "timing": self.timing.to_dict(),
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> RunSpec:
        """Any stored shape: a learner stored before a choice existed gets what it ran with
        (``LearnerConfig.from_dict``), a spec without a clock the study's (``StudyClock.of``)."""
        return cls(
            TaskSpec.from_dict(data["task"]),
            LearnerConfig.from_dict(data["learner"]),
            StopRule.from_dict(data["stop"]),
            StudyClock.of(data),
        )


@dataclass(frozen=True)
class ControlSpec:
    """The control period's run: the participant drives on ``task`` until the robot has
    reached the water ``goals_needed`` times (or ``max_steps`` moves)."""

    task: TaskSpec
    goals_needed: int
    max_steps: int = CONTROL_MAX_STEPS

    def to_dict(self) -> dict[str, Any]:
        return {
            "control": True,
            "task": self.task.to_dict(),
            "goals_needed": self.goals_needed,
            "max_steps": self.max_steps,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ControlSpec:
        data = control_spec(data)
        return cls(TaskSpec.from_dict(data["task"]), int(data["goals_needed"]), data["max_steps"])


def load_run_spec(data: dict[str, Any]) -> RunSpec | ControlSpec:
    """The one reader of a stored ``run_spec``, whatever it was stored as."""
    return ControlSpec.from_dict(data) if data.get("control") else RunSpec.from_dict(data)


@dataclass(frozen=True)
class StepTaken:
    """One move, as shown to the trainer and as logged."""

    step: int
    episode: int
    cell: Cell
    action: int
    next_cell: Cell
    goal: bool
    pit: bool
    goals: int
    steps_left: int
    td_updates: int
    participant_now: float | None
    finished: tuple[FinishedStep, ...]
    end_reason: str | None  # set on the last step of the run


@dataclass(frozen=True)
class RunFinished:
    reason: str
    steps: int
    goals: int
    finished: tuple[FinishedStep, ...]


class Engine(Protocol):
    """What a driver asks of a run, whichever its phase: the control period, where the
    participant moves the robot, or practice and training, where a learner does and the
    participant's presses teach it (``learns``). An operation a phase does not have raises
    ``RuntimeError``; a driver asks ``learns`` first."""

    task: Task
    position: int
    steps: int
    episode: int
    goals: int

    @property
    def learns(self) -> bool: ...

    @property
    def ended(self) -> bool: ...

    @property
    def end_reason(self) -> str | None:
        """Set once the run has taken its last step (or been ended)."""
        ...

    @property
    def steps_left(self) -> int | None: ...

    @property
    def goals_needed(self) -> int | None: ...

    @property
    def credit_window_s(self) -> float | None:
        """The longest reaction delay a press is credited over (None: presses teach nothing)."""
        ...

    @property
    def reported_clock(self) -> float | None:
        """The latest participant time the engine was given: by a "shown" report, a press or
        ``report_clock``. Every press stamped before it has reached the driver."""
        ...

    def report_clock(self, participant_time: float) -> None:
        """The page vouches for its clock at this time (a clock report, or any message)."""
        ...

    @property
    def paused(self) -> bool:
        """Between ``pause`` and ``resume``: no step may be taken (``step_due``, ``move``)."""
        ...

    def pause(self) -> None: ...

    def resume(self) -> None: ...

    @property
    def plans_off_loop(self) -> bool: ...

    def move(self, action: int) -> StepTaken: ...

    def step_due(self, participant_now: float | None = None, *, plan: bool = True) -> StepTaken: ...

    def run_pending_plan(self) -> int: ...

    def shown(self, step: int, participant_time: float) -> None: ...

    def press(
        self, seq: int, value: float, participant_time: float, step_on_screen: int
    ) -> None: ...

    def too_late(self, participant_time: float) -> bool:
        """Whether a press at this time comes after a step it could have credited finished."""
        ...

    def end(
        self, participant_end: float | None = None, reason: str | None = None
    ) -> RunFinished: ...

    def snapshot(self) -> dict[str, Any] | None: ...


class LearnerEngine:
    """A learner acting in a task under a stop rule, driven by explicit events."""

    learns = True
    goals_needed = None

    def __init__(self, spec: RunSpec, seed: int) -> None:
        self.spec = spec
        self.seed = seed
        self.task: Task = make_task(spec.task)
        self.learner = Learner(self.task, spec.learner, seed, spec.timing)
        self.position = self.task.start
        self.steps = 0
        self.episode = 0
        self.goals = 0
        self.pits = 0
        self.end_reason: str | None = None
        self.ended = False
        self.paused = False

    def pause(self) -> None:
        self.paused = True

    def resume(self) -> None:
        self.paused = False

    @property
    def steps_left(self) -> int:
        return self.spec.stop.max_steps - self.steps

    @property
    def credit_window_s(self) -> float:
        return self.learner.credit.delay.max_delay

    @property
    def reported_clock(self) -> float | None:
        clock = self.learner.credit.clock
        return clock if math.isfinite(clock) else None

    @property
    def plans_off_loop(self) -> bool:
        return self.learner.plans_off_loop

    def run_pending_plan(self) -> int:
        return self.learner.run_pending_plan()

    def too_late(self, participant_time: float) -> bool:
        return self.learner.credit.too_late(participant_time)

    def report_clock(self, participant_time: float) -> None:
        self.learner.credit.advance_clock(participant_time)

    def snapshot(self) -> dict[str, Any]:
        return self.learner.snapshot()

    def move(self, action: int) -> StepTaken:
        raise RuntimeError("the agent chooses its own moves")

    def step_due(self, participant_now: float | None = None, *, plan: bool = True) -> StepTaken:
        """The next step. With ``plan=False`` its planning is left pending (``td_updates``
        is 0 until the driver runs ``learner.run_pending_plan``; see ``Learner.act``)."""
        if self.end_reason is not None:
            raise RuntimeError("the run is over")
        if self.paused:
            raise RuntimeError("the run is paused: no step is due until it resumes")
        state = self.position
        decision = self.learner.act(state, participant_now, plan=plan)
        landed = int(self.task.env_next[state, decision.action])
        goal = landed == self.task.goal
        pit = self.task.pit is not None and landed == self.task.pit
        step = StepTaken(
            step=decision.step,
            episode=self.episode,
            cell=self.task.cells[state],
            action=decision.action,
            next_cell=self.task.cells[landed],
            goal=goal,
            pit=pit,
            goals=self.goals + goal,
            steps_left=self.steps_left - 1,
            td_updates=decision.td_updates,
            participant_now=participant_now,
            finished=decision.finished,
            end_reason=None,
        )
        self.steps += 1
        self.goals += goal
        self.pits += pit
        if goal or pit:
            self.episode += 1
        self.position = self.task.position_after(state, decision.action)
        self.end_reason = self.spec.stop.reason(self.steps, self.goals)
        if self.end_reason is not None:
            step = StepTaken(**{**step.__dict__, "end_reason": self.end_reason})
        return step

    def shown(self, step: int, participant_time: float) -> None:
        self.learner.step_shown(step, participant_time)

    def press(self, seq: int, value: float, participant_time: float, step_on_screen: int) -> None:
        self.learner.press(seq, value, participant_time, step_on_screen)

    def end(self, participant_end: float | None = None, reason: str | None = None) -> RunFinished:
        """Finish the run (the stop rule's reason, or ``reason`` when it is cut short)."""
        if self.ended:
            raise RuntimeError("the run has already ended")
        self.ended = True
        final_reason = reason or self.end_reason or "stopped"
        self.end_reason = final_reason
        finished = self.learner.finish(participant_end)
        return RunFinished(final_reason, self.steps, self.goals, finished)

    def apply(self, event: EngineEvent) -> StepTaken | RunFinished | None:
        if isinstance(event, StepDue):
            return self.step_due(event.now)
        if isinstance(event, Shown):
            self.shown(event.step, event.time)
            return None
        if isinstance(event, Press):
            self.press(event.seq, event.value, event.time, event.step_on_screen)
            return None
        if isinstance(event, Paused):
            self.pause()
            return None
        if isinstance(event, Resumed):
            self.resume()
            return None
        return self.end(event.time)


class ControlEngine:
    """The control period: the participant drives the robot with the arrow keys until it
    has reached the water ``goals_needed`` times. No learner; the same step records."""

    learns = False
    steps_left = None
    credit_window_s = None
    reported_clock = None
    plans_off_loop = False

    def __init__(self, spec: ControlSpec) -> None:
        self.task = make_task(spec.task)
        self.goals_needed = spec.goals_needed
        self.max_steps = spec.max_steps
        self.position = self.task.start
        self.steps = 0
        self.episode = 0
        self.goals = 0
        self.ended = False
        self.paused = False

    def pause(self) -> None:
        self.paused = True

    def resume(self) -> None:
        self.paused = False

    @property
    def done(self) -> bool:
        return self.end_reason is not None

    @property
    def end_reason(self) -> str | None:
        if self.goals >= self.goals_needed:
            return END_GOALS
        return END_STEPS if self.steps >= self.max_steps else None

    def end(self, participant_end: float | None = None, reason: str | None = None) -> RunFinished:
        self.ended = True
        return RunFinished(reason or self.end_reason or "stopped", self.steps, self.goals, ())

    def snapshot(self) -> None:
        return None

    def too_late(self, participant_time: float) -> bool:
        return False

    def report_clock(self, participant_time: float) -> None:
        """The control period keeps no clock: moves are not credited."""

    def _learns_nothing(self) -> RuntimeError:
        return RuntimeError("the control period has no learner")

    def step_due(self, participant_now: float | None = None, *, plan: bool = True) -> StepTaken:
        raise self._learns_nothing()

    def run_pending_plan(self) -> int:
        raise self._learns_nothing()

    def shown(self, step: int, participant_time: float) -> None:
        raise self._learns_nothing()

    def press(self, seq: int, value: float, participant_time: float, step_on_screen: int) -> None:
        raise self._learns_nothing()

    def move(self, action: int) -> StepTaken:
        if self.done:
            raise RuntimeError("the control period is over")
        if self.paused:
            raise RuntimeError("the control period is paused")
        state = self.position
        landed = int(self.task.env_next[state, action])
        goal = landed == self.task.goal
        pit = self.task.pit is not None and landed == self.task.pit
        self.steps += 1
        self.goals += goal
        step = StepTaken(
            step=self.steps - 1,
            episode=self.episode,
            cell=self.task.cells[state],
            action=action,
            next_cell=self.task.cells[landed],
            goal=goal,
            pit=pit,
            goals=self.goals,
            steps_left=self.max_steps - self.steps,
            td_updates=0,
            participant_now=None,
            finished=(),
            end_reason=self.end_reason,
        )
        if goal or pit:
            self.episode += 1
        self.position = self.task.position_after(state, action)
        return step
