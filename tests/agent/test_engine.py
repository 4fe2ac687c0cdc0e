from __future__ import annotations

import numpy as np

from agent.config import LearnerConfig
from agent.engine import (
    ControlEngine,
    ControlSpec,
    LearnerEngine,
    RunFinished,
    RunSpec,
    StepTaken,
    StopRule,
)
from agent.events import EngineEvent, Press, RunEnded, Shown, StepDue
from agent.gridworld import DOWN, LEFT, RIGHT, UP, TaskSpec
from agent.replay import replay_run

SHORTEST = [LEFT] * 4 + [DOWN] * 5 + [RIGHT] * 5 + [UP] * 5


def test_stop_rule_reasons() -> None:
    rule = StopRule(max_steps=300, max_goals=5)
    assert rule.reason(10, 4) is None
    assert rule.reason(10, 5) == "goals"
    assert rule.reason(300, 0) == "steps"
    assert StopRule(450, None).reason(449, 30) is None
    assert StopRule.from_dict(rule.to_dict()) == rule


def test_control_period_ends_after_two_goals_and_restarts_at_start() -> None:
    control = ControlEngine(ControlSpec(TaskSpec(), goals_needed=2))
    steps = [control.move(a) for a in SHORTEST]
    assert steps[-1].goal and steps[-1].next_cell == (5, 0) and steps[-1].goals == 1
    assert control.task.cells[control.position] == (4, 0)  # reappears at the start
    assert not control.done
    steps = [control.move(a) for a in SHORTEST]
    assert control.done and steps[-1].end_reason == "goals"
    assert steps[-1].episode == 1


def scripted_events(engine: LearnerEngine, n: int, seed: int) -> list[EngineEvent]:
    """Drive ``engine`` with a trainer that rewards shortest-path moves; return its log."""
    rng = np.random.default_rng(seed)
    log: list[EngineEvent] = []
    good = {
        engine.task.state_of(c): a
        for c, a in zip(
            [
                (4, 0),
                (3, 0),
                (2, 0),
                (1, 0),
                (0, 0),
                (0, 1),
                (0, 2),
                (0, 3),
                (0, 4),
                (0, 5),
                (1, 5),
                (2, 5),
                (3, 5),
                (4, 5),
                (5, 5),
                (5, 4),
                (5, 3),
                (5, 2),
                (5, 1),
            ],
            SHORTEST,
            strict=True,
        )
    }
    now, seq = 0.0, 0
    for _ in range(n):
        state = engine.position
        log.append(StepDue(now))
        out = engine.step_due(now)
        log.append(Shown(out.step, now + 0.02))
        engine.shown(out.step, now + 0.02)
        if rng.random() < 0.8:
            seq += 1
            value = 1.0 if good.get(state) == out.action else -1.0
            t = now + 0.02 + float(rng.uniform(0.15, 0.6))
            log.append(Press(seq, value, t, out.step))
            engine.press(seq, value, t, out.step)
        now += 0.8
        if out.end_reason:
            break
    log.append(RunEnded(now))
    engine.end(now)
    return log


def test_run_stops_at_max_goals_or_steps_and_counts_episodes() -> None:
    spec = RunSpec(TaskSpec(), LearnerConfig(gamma=0.99), StopRule(max_steps=300, max_goals=2))
    engine = LearnerEngine(spec, seed=1)
    scripted_events(engine, 300, seed=2)
    assert engine.end_reason in {"goals", "steps"}
    assert engine.steps <= 300
    if engine.end_reason == "goals":
        assert engine.goals == 2 and engine.episode == 2


def test_replay_reproduces_a_logged_run() -> None:
    spec = RunSpec(TaskSpec(episodic=True, pit=True), LearnerConfig(gamma=0.7), StopRule(120, 3))
    live = LearnerEngine(spec, seed=4)
    log = scripted_events(live, 120, seed=4)
    replayed, outputs = replay_run(spec, 4, log)
    assert replayed.steps == live.steps and replayed.goals == live.goals
    assert replayed.pits == live.pits and replayed.position == live.position
    assert replayed.learner.model.to_dict() == live.learner.model.to_dict()
    assert isinstance(outputs[-1], RunFinished)
    assert all(isinstance(o, StepTaken) for o in outputs[:-1])


def test_run_spec_round_trips() -> None:
    spec = RunSpec(TaskSpec(pit=True), LearnerConfig(algorithm="avi"), StopRule(450, None))
    assert RunSpec.from_dict(spec.to_dict()) == spec
