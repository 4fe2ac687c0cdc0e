"""The TAMER model Ĥ(s, a) of the trainer's reward: linear in RBF features, one block per action.

Only one action block is non-zero for a given (s, a), so the weights are kept as a matrix
``W[action, feature]`` and Ĥ(s, a) = W[a] · φ(s). Learning is incremental gradient descent
on squared error, ``w ← w + α (label − w·φ) φ``, from weights 0, with α = 0.2 (001, fn. 10).
"""

from __future__ import annotations

import numpy as np

from agent.features import FloatArray
from agent.gridworld import N_ACTIONS


class RewardModel:
    def __init__(self, features: FloatArray, learning_rate: float = 0.2) -> None:
        self.features = features
        self.learning_rate = learning_rate
        self.weights: FloatArray = np.zeros((N_ACTIONS, features.shape[1]))
        self.updates = 0

    def predict(self, state: int, action: int) -> float:
        return float(self.weights[action] @ self.features[state])

    def update(self, state: int, action: int, label: float) -> float:
        """One gradient step towards ``label``; returns the error before the step."""
        phi = self.features[state]
        error = label - float(self.weights[action] @ phi)
        self.weights[action] += self.learning_rate * error * phi
        self.updates += 1
        return error

    def table(self) -> FloatArray:
        """Ĥ for every (state, action): shape (n_states, n_actions)."""
        return np.ascontiguousarray(self.features @ self.weights.T)
