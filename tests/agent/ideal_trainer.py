"""A trainer who rewards every move on a shortest path and punishes every other move, at
one fixed reaction time."""

from __future__ import annotations

from agent.engine import LearnerEngine, RunSpec
from agent.gridworld import optimal_actions
from agent.timing import seconds_to_next_step


def goals_with_an_ideal_trainer(spec: RunSpec, seed: int) -> int:
    engine = LearnerEngine(spec, seed)
    best = optimal_actions(engine.task)
    now, seq = 0.0, 0
    while engine.end_reason is None:
        state = engine.position
        step = engine.step_due(now)
        engine.shown(step.step, now)
        seq += 1
        value = 1.0 if step.action in best[state] else -1.0
        engine.press(seq, value, now + REACTION_S, step.step)
        now += seconds_to_next_step(step.goal or step.pit)
    engine.end(now)
    return engine.goals


REACTION_S = 0.6
