"""003's k-nearest-neighbour Ĥ (Algorithm 1) against a literal, loop-by-loop reference on
random samples, against hand-computed values, and as a learner: it learns only from steps a
press credited, replays exactly, and a myopic TAMER on it can be taught Loop-Maze."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from agent.config import LearnerConfig
from agent.engine import LearnerEngine, RunSpec, StopRule
from agent.gridworld import Cell, TaskSpec
from agent.learner import Learner
from agent.reward_model import NearestNeighbourModel
from tests.agent.ideal_trainer import goals_with_an_ideal_trainer

Sample = tuple[Cell, int, float]


def algorithm_1(samples: list[Sample], query: Cell, action: int) -> float:
    """003's Algorithm 1 as written: k = floor(sqrt(|M_a|)) times, the nearest sample not yet
    taken (the first learned among equals), its label times max(1 − d/2, 1/(1 + 5d))."""
    mine = [(cell, label) for cell, a, label in samples if a == action]
    k = math.floor(math.sqrt(len(mine)))
    if k == 0:
        return 0.0
    dims = range(2)
    low = [min(cell[i] for cell, _, _ in samples) for i in dims]
    high = [max(cell[i] for cell, _, _ in samples) for i in dims]

    def norm(cell: Cell) -> list[float]:
        return [0.0 if high[i] == low[i] else (cell[i] - low[i]) / (high[i] - low[i]) for i in dims]

    def distance(a: Cell, b: Cell) -> float:
        return math.sqrt(sum((x - y) ** 2 for x, y in zip(norm(a), norm(b), strict=True)))

    taken: set[int] = set()
    total = 0.0
    for _ in range(k):
        nn = min(
            (i for i in range(len(mine)) if i not in taken),
            key=lambda i: (distance(mine[i][0], query), i),
        )
        taken.add(nn)
        d = distance(mine[nn][0], query)
        total += mine[nn][1] * max(1 - d / 2, 1 / (1 + 5 * d))
    return total / k


@pytest.mark.parametrize("seed", range(6))
def test_equals_the_literal_algorithm_on_random_samples(seed: int) -> None:
    rng = np.random.default_rng(seed)
    cells = [(x, y) for y in range(7) for x in range(9)]
    model = NearestNeighbourModel(cells)
    samples: list[Sample] = []
    for _ in range(int(rng.integers(0, 120))):
        state, action = int(rng.integers(len(cells))), int(rng.integers(4))
        label = float(rng.choice([-1.0, 1.0]) * rng.random())
        model.update(state, action, label)
        samples.append((cells[state], action, label))
    table = model.table()
    for s, cell in enumerate(cells):
        for a in range(4):
            assert table[s, a] == pytest.approx(algorithm_1(samples, cell, a), abs=1e-12)


def test_hand_computed_prediction() -> None:
    cells = [(x, y) for y in range(5) for x in range(5)]
    model = NearestNeighbourModel(cells)
    index = {cell: i for i, cell in enumerate(cells)}
    assert model.predict(index[(0, 0)], 0) == 0.0  # no samples: k = 0
    for cell, label in [((0, 0), 1.0), ((4, 0), -1.0), ((0, 4), 0.5), ((4, 4), 1.0)]:
        model.update(index[cell], 0, label)
    # k = 2; from (0, 0) the normalised distances are 0, 1, 1, √2: the first sample, then
    # (4, 0) (learned before (0, 4)): (1·1 + (−1)·max(1/2, 1/6)) / 2
    assert model.predict(index[(0, 0)], 0) == pytest.approx(0.25)
    # another action's samples are never neighbours, but set the normalisation's range
    assert model.predict(index[(0, 0)], 1) == 0.0


def knn_tamer(max_steps: int) -> RunSpec:
    return RunSpec(
        TaskSpec(), LearnerConfig(reward_model="knn", gamma=0.0), StopRule(max_steps, None)
    )


def test_learns_only_from_credited_steps_and_restores_exactly() -> None:
    spec = knn_tamer(40)
    engine = LearnerEngine(spec, seed=5)
    now = 0.0
    for k in range(30):
        step = engine.step_due(now)
        engine.shown(step.step, now)
        if k % 3 == 0:  # a press on every third step only
            engine.press(k, 1.0, now + 0.6, step.step)
        now += 0.8
    learner = engine.learner
    # 28 steps are finished by the last one's time (the linear model learns 28 samples);
    # k-NN learns the 10 that a press credited
    assert learner.model.updates == 10
    linear = LearnerEngine(replace(spec, learner=replace(spec.learner, reward_model="linear")), 5)
    now = 0.0
    for k in range(30):
        step = linear.step_due(now)
        linear.shown(step.step, now)
        if k % 3 == 0:
            linear.press(k, 1.0, now + 0.6, step.step)
        now += 0.8
    assert linear.learner.model.updates == 28
    restored = Learner.restore(learner.snapshot())
    assert restored.model.to_dict() == learner.model.to_dict()
    np.testing.assert_array_equal(restored.reward_table(), learner.reward_table())


def test_a_myopic_tamer_on_knn_can_be_taught_loop_maze() -> None:
    """The idealised trainer of test_teachability: +1 after each shortest-path move, −1
    after any other, pressed inside the credit window."""
    goals = [goals_with_an_ideal_trainer(knn_tamer(300), seed) for seed in (1, 2, 3)]
    assert min(goals) >= 5, goals
