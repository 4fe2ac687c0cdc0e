from __future__ import annotations

import numpy as np
import pytest

from agent.features import state_features
from agent.gridworld import Task
from agent.reward_model import LinearRewardModel


def test_first_update_moves_weights_by_alpha_label_phi(loop_maze: Task) -> None:
    phi = state_features(loop_maze)
    model = LinearRewardModel(phi, learning_rate=0.2)
    s = loop_maze.start
    error = model.update(s, 2, 1.0)
    assert error == 1.0
    np.testing.assert_allclose(model.weights[2], 0.2 * phi[s])
    assert model.predict(s, 2) == pytest.approx(0.2 * float(phi[s] @ phi[s]))
    assert model.predict(s, 0) == 0.0  # other action blocks untouched


def test_second_update_uses_the_new_prediction(loop_maze: Task) -> None:
    phi = state_features(loop_maze)
    model = LinearRewardModel(phi, learning_rate=0.2)
    s = loop_maze.start
    model.update(s, 1, -1.0)
    norm = float(phi[s] @ phi[s])
    prediction = -0.2 * norm
    model.update(s, 1, 0.0)  # a label-0 step is an update too
    expected = -0.2 * phi[s] + 0.2 * (0.0 - prediction) * phi[s]
    np.testing.assert_allclose(model.weights[1], expected)
    assert model.updates == 2


def test_table_matches_predictions(loop_maze: Task) -> None:
    rng = np.random.default_rng(3)
    model = LinearRewardModel(state_features(loop_maze))
    model.weights = rng.normal(size=model.weights.shape)
    table = model.table()
    for s in range(loop_maze.n_states):
        for a in range(4):
            assert table[s, a] == pytest.approx(model.predict(s, a))
