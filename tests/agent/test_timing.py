"""The study's timing around the end of an episode (``agent.timing``), from the authors' loop:
a tick every 800 ms; after the move into the water one tick ends the episode, a 1,000 ms
pause follows, one tick draws the start, and the next tick is the first move."""

from __future__ import annotations

import itertools
from dataclasses import replace

import numpy as np
import pytest

from agent.credit import FinishedStep
from agent.events import Press, StepDue
from agent.presets import get_preset
from agent.simulation import simulate_session
from agent.timing import STEP_S, seconds_to_next_step, seconds_to_start_drawn
from agent.trainers import get_population


def test_the_move_into_the_water_stays_on_screen_2_6_s_and_the_start_shows_at_1_8_s() -> None:
    assert STEP_S == 0.8
    assert seconds_to_next_step(False) == 0.8
    assert seconds_to_next_step(True) == pytest.approx(0.8 + 0.8 + 1.0)
    assert seconds_to_start_drawn() == pytest.approx(0.8 + 1.0)
    assert seconds_to_next_step(True, 0.1, 0.0) == pytest.approx(0.2)


def goal_moves_of(
    credit: str,
) -> tuple[list[FinishedStep], list[Press], list[FinishedStep]]:
    """A simulated continuing session's moves into the water, finished, its presses, and
    every step it finished."""
    spec = get_preset("local-bias").conditions[0].run
    spec = replace(spec, learner=replace(spec.learner, episode_end_credit=credit))  # type: ignore[arg-type]
    rng = np.random.default_rng(4)  # a trainer who gets there
    session = simulate_session(spec, 4, get_population("crowd").draw(rng), rng)
    due = [e.now for e in session.events if isinstance(e, StepDue) and e.now is not None]
    assert len(due) == len(session.steps)
    for step, (now, later) in zip(session.steps, itertools.pairwise(due), strict=False):
        assert later - now == pytest.approx(2.6 if step.goal else 0.8)
    assert session.finished is not None
    finished = {f.step: f for s in session.steps for f in s.finished} | {
        f.step: f for f in session.finished.finished
    }
    goals = [finished[s.step] for s in session.steps[:-1] if s.goal]
    assert goals, "the simulated trainer never taught the agent to reach the water"
    for goal in goals:
        assert goal.start is not None and goal.end is not None
        assert goal.end - goal.start == pytest.approx(2.6, abs=0.03)  # display latency
    presses = [e for e in session.events if isinstance(e, Press)]
    return goals, presses, list(finished.values())


def test_with_full_credit_the_move_into_the_water_is_creditable_throughout() -> None:
    goals, presses, _ = goal_moves_of("full")
    fully_inside = 0
    for goal in goals:
        assert goal.start is not None and goal.end is not None
        # a press whose every possible delay (0.15–0.40 s) points inside the interval
        for press in presses:
            if goal.start + 0.40 <= press.time < goal.end + 0.15:
                assert dict(goal.credits)[press.seq] == pytest.approx(1.0)
                fully_inside += 1
    assert fully_inside > 0


def test_as_run_continuing_credit_loses_the_presses_before_the_episode_end_tick() -> None:
    """DPForceContAgent: presses made while the move into the water is on screen, before
    the agent_end tick one period later, credit no step at all; those after it credit the
    move."""
    goals, presses, every_step = goal_moves_of("as-run")
    credited: dict[int, float] = {}
    for finished in every_step:
        for seq, share in finished.credits:
            credited[seq] = credited.get(seq, 0.0) + share
    lost = kept = 0
    for goal in goals:
        assert goal.start is not None and goal.end is not None
        for press in presses:
            if goal.start <= press.time < goal.start + STEP_S:
                assert press.seq not in credited
                lost += 1
            elif goal.start + STEP_S + 0.40 <= press.time < goal.end + 0.15:
                assert credited[press.seq] == pytest.approx(1.0)
                kept += 1
    assert lost > 0 and kept > 0
