"""Simulated trainers: each habit does what its documentation says, reproducibly."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from agent.gridworld import DOWN, LEFT, RIGHT, UP, Task
from agent.trainers import POPULATIONS, SeenStep, SimulatedTrainer, TrainerProfile, get_population

STRICT = TrainerProfile(
    "strict",
    react_probability=1.0,
    burst_probability=0.0,
    reward_optimal=1.0,
    punish_suboptimal=1.0,
    positive_bias=0.0,
    mistake_rate=0.0,
    celebration_presses=0,
)


def trainer(task: Task, profile: TrainerProfile, seed: int = 0) -> SimulatedTrainer:
    return SimulatedTrainer(task, profile, np.random.default_rng(seed))


def move(task: Task, cell: tuple[int, int], action: int, step: int = 0) -> SeenStep:
    landed = task.cells[int(task.env_next[task.state_of(cell), action])]
    return SeenStep(step, cell, landed, action, landed == task.cells[task.goal], False)


def test_policy_shaping_rewards_shortest_path_moves_and_punishes_others(loop_maze: Task) -> None:
    t = trainer(loop_maze, STRICT)
    assert [v for _, v in t.react(move(loop_maze, (4, 0), LEFT), 0.0)] == [1.0]
    assert [v for _, v in t.react(move(loop_maze, (0, 0), RIGHT), 0.0)] == [-1.0]
    assert [v for _, v in t.react(move(loop_maze, (4, 0), UP), 0.0)] == [-1.0]  # a bump


def test_reaction_delays_are_a_few_hundred_milliseconds(loop_maze: Task) -> None:
    t = trainer(loop_maze, STRICT, seed=3)
    delays = np.array(
        [t.react(move(loop_maze, (4, 0), LEFT), 10.0)[0][0] - 10.0 for _ in range(5000)]
    )
    assert delays.min() >= 0.10
    assert delays.mean() == pytest.approx(0.10 + 2 * 0.16, abs=0.01)  # offset + shape·scale
    assert 0.85 < np.mean((delays > 0.15) & (delays < 0.8)) < 0.95


def test_goal_celebration_is_a_burst_of_rewards(loop_maze: Task) -> None:
    t = trainer(loop_maze, replace(STRICT, celebration_presses=4))
    presses = t.react(move(loop_maze, (5, 1), UP), 2.0)
    assert [v for _, v in presses] == [1.0] * 4
    times = [p for p, _ in presses]
    assert np.allclose(np.diff(times), STRICT.burst_gap)


def test_positive_bias_rewards_harmless_moves_but_not_bumps(loop_maze: Task) -> None:
    t = trainer(loop_maze, replace(STRICT, positive_bias=0.5), seed=4)
    harmless = [t.react(move(loop_maze, (0, 0), RIGHT), 0.0)[0][1] for _ in range(4000)]
    assert np.mean(np.array(harmless) > 0) == pytest.approx(0.5, abs=0.03)
    bumps = [t.react(move(loop_maze, (4, 0), UP), 0.0)[0][1] for _ in range(500)]
    assert set(bumps) == {-1.0}


def test_mistakes_flip_the_sign_at_their_rate(loop_maze: Task) -> None:
    t = trainer(loop_maze, replace(STRICT, mistake_rate=0.2), seed=5)
    values = [t.react(move(loop_maze, (4, 0), LEFT), 0.0)[0][1] for _ in range(5000)]
    assert np.mean(np.array(values) < 0) == pytest.approx(0.2, abs=0.02)


def test_impatient_trainer_punishes_more(loop_maze: Task) -> None:
    profile = replace(STRICT, punish_suboptimal=0.3, positive_bias=0.3, adaptation=0.5, patience=20)

    def punish_rate(t: SimulatedTrainer, n: int) -> float:
        values = [t.react(move(loop_maze, (0, 0), RIGHT, k), 0.0) for k in range(n)]
        return float(np.mean([bool(v) and v[0][1] < 0 for v in values]))

    patient = punish_rate(trainer(loop_maze, profile, 6), 20)
    impatient_trainer = trainer(loop_maze, profile, 6)
    punish_rate(impatient_trainer, 21)
    later = punish_rate(impatient_trainer, 2000)
    assert patient < 0.6 < later


def test_react_probability_and_bursts(loop_maze: Task) -> None:
    t = trainer(
        loop_maze, replace(STRICT, react_probability=0.3, burst_probability=0.5, burst_max=3), 7
    )
    counts = np.array([len(t.react(move(loop_maze, (4, 0), LEFT), 0.0)) for _ in range(5000)])
    assert np.mean(counts > 0) == pytest.approx(0.3, abs=0.02)
    assert set(counts[counts > 0]) == {1, 2, 3}


def test_populations_by_name_and_reproducible_draws() -> None:
    assert {"crowd", "balanced", "negative"} <= set(POPULATIONS)
    crowd = get_population("crowd")
    a = [crowd.draw(np.random.default_rng(9)) for _ in range(3)]
    b = [crowd.draw(np.random.default_rng(9)) for _ in range(3)]
    assert a == b
    names = {crowd.draw(np.random.default_rng(s)).name for s in range(200)}
    assert {"positive-shaper", "balanced-shaper", "celebrator", "adapter"} <= names
    with pytest.raises(KeyError):
        get_population("robots")


def test_negative_population_punishes_more_than_it_rewards(loop_maze: Task) -> None:
    rng = np.random.default_rng(10)
    profile = get_population("negative").draw(rng)
    t = SimulatedTrainer(loop_maze, profile, rng)
    values = [
        v
        for k in range(2000)
        for _, v in t.react(move(loop_maze, (4, 0), [LEFT, DOWN][k % 2], k), 0.0)
    ]
    assert np.mean(np.array(values) < 0) > 0.5
