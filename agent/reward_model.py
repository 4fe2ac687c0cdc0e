"""Models Ĥ(s, a) of the trainer's reward, learned from the credit assigner's samples.

* ``LinearRewardModel`` (the grid-world studies, 000/001): linear in RBF features, one block
  per action. Only one action block is non-zero for a given (s, a), so the weights are kept
  as a matrix ``W[action, feature]`` and Ĥ(s, a) = W[a] · φ(s). Learning is incremental
  gradient descent on squared error, ``w ← w + α (label − w·φ) φ``, from weights 0, with
  α = 0.2 (001, fn. 10). Every finished step is a sample, its label 0 if no press credited it.
* ``NearestNeighbourModel`` (the Nexi robot, 003, Algorithm 1): k-nearest neighbours with
  one sample set per action (no generalisation between actions), k = ⌊√n⌋ of that action's
  n samples, Ĥ = 0 while k = 0. The distance is Euclidean over the state's features, each
  normalised to [0, 1] by the minimum and maximum seen across all samples (a dimension in
  which every sample agrees contributes 0), and each neighbour's label is shrunk towards 0
  by max(1 − d/2, 1/(1 + 5d)). Neighbours at equal distance are taken in the order their
  samples were learned. 003's robot described a state by two continuous features (distance
  and angle to the artifact); on a grid the features are the cell's column and row. A sample
  is a step that at least one press credited, labelled with the aggregate credited reward:
  003's robot learned from feedback given, and a step nobody rewarded or punished carries
  none (the linear model's zero labels would crowd out every neighbour set).

Both learn only through ``update``, draw no random numbers and keep what they learned as
plain data (``to_dict``), so a run replays and restores exactly.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, Literal, Protocol, get_args

import numpy as np

from agent.features import FloatArray
from agent.gridworld import N_ACTIONS, Cell

RewardModelKind = Literal["linear", "knn"]
REWARD_MODELS: tuple[str, ...] = get_args(RewardModelKind)


class RewardModel(Protocol):
    updates: int
    """Samples learned from."""

    def predict(self, state: int, action: int) -> float: ...

    def learns_from(self, credited: bool) -> bool:
        """Whether a finished step is a sample: ``credited`` if a press credited it."""
        ...

    def update(self, state: int, action: int, label: float) -> float:
        """Learn one sample; returns the prediction's error before it."""
        ...

    def table(self) -> FloatArray:
        """Ĥ for every (state, action): shape (n_states, n_actions)."""
        ...

    def to_dict(self) -> dict[str, Any]: ...

    def load(self, data: dict[str, Any]) -> None:
        """What ``to_dict`` saved (a snapshot's model), in place."""
        ...


class LinearRewardModel:
    def __init__(self, features: FloatArray, learning_rate: float = 0.2) -> None:
        self.features = features
        self.learning_rate = learning_rate
        self.weights: FloatArray = np.zeros((N_ACTIONS, features.shape[1]))
        self.updates = 0

    def predict(self, state: int, action: int) -> float:
        return float(self.weights[action] @ self.features[state])

    def learns_from(self, credited: bool) -> bool:
        return True

    def update(self, state: int, action: int, label: float) -> float:
        """One gradient step towards ``label``; returns the error before the step."""
        phi = self.features[state]
        weights = self.weights[action]  # a view: updated in place
        error = label - float(weights @ phi)
        weights += self.learning_rate * error * phi
        self.updates += 1
        return error

    def table(self) -> FloatArray:
        return np.ascontiguousarray(self.features @ self.weights.T)

    def to_dict(self) -> dict[str, Any]:
        return {"weights": self.weights.tolist(), "reward_updates": self.updates}

    def load(self, data: dict[str, Any]) -> None:
        self.weights = np.asarray(data["weights"], dtype=np.float64)
        self.updates = int(data["reward_updates"])


def shrinkage(distance: FloatArray) -> FloatArray:
    """003, Algorithm 1, line 11: how much of a neighbour's label counts at ``distance``."""
    result: FloatArray = np.maximum(1.0 - distance / 2.0, 1.0 / (1.0 + 5.0 * distance))
    return result


class NearestNeighbourModel:
    def __init__(self, cells: Sequence[Cell], n_actions: int = N_ACTIONS) -> None:
        self.cells = list(cells)
        """The state features: each state's (column, row)."""
        self.points: FloatArray = np.array(cells, dtype=np.float64)
        self.n_actions = n_actions
        self.samples: list[tuple[Cell, int, float]] = []
        """(state features, action, label) in the order learned."""
        self.updates = 0

    def predict(self, state: int, action: int) -> float:
        scale = self._scale()
        query = self._normalised(self.points[state : state + 1], scale)
        return float(self._predictions(query, action, scale)[0])

    def learns_from(self, credited: bool) -> bool:
        return credited

    def update(self, state: int, action: int, label: float) -> float:
        error = label - self.predict(state, action)
        self.samples.append((self.cells[state], action, float(label)))
        self.updates += 1
        return error

    def table(self) -> FloatArray:
        scale = self._scale()  # the samples' range, shared by every action's neighbours
        queries = self._normalised(self.points, scale)
        return np.ascontiguousarray(
            np.stack([self._predictions(queries, a, scale) for a in range(self.n_actions)], axis=1)
        )

    def _scale(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(minimum, span, counts) of the samples' features over all actions: a dimension
        all samples agree on counts 0."""
        every = np.array([cell for cell, _, _ in self.samples] or [(0, 0)], dtype=np.float64)
        low, high = every.min(axis=0), every.max(axis=0)
        return low, np.where(high > low, high - low, 1.0), (high > low).astype(np.float64)

    @staticmethod
    def _normalised(
        points: FloatArray, scale: tuple[FloatArray, FloatArray, FloatArray]
    ) -> FloatArray:
        # (v − min) / (max − min) as written, so that equal distances are equal floats
        low, span, counts = scale
        result: FloatArray = (points - low) / span * counts
        return result

    def _predictions(
        self, queries: FloatArray, action: int, scale: tuple[FloatArray, FloatArray, FloatArray]
    ) -> FloatArray:
        """Ĥ(q, action) for each row of ``queries`` (normalised state features)."""
        mine = [(cell, label) for cell, a, label in self.samples if a == action]
        k = math.isqrt(len(mine))
        if k == 0:
            return np.zeros(len(queries))
        states = self._normalised(np.array([cell for cell, _ in mine], dtype=np.float64), scale)
        labels = np.array([label for _, label in mine])
        distance = np.sqrt(((queries[:, None, :] - states[None, :, :]) ** 2).sum(axis=2))
        nearest = np.argsort(distance, axis=1, kind="stable")[:, :k]  # ties: learned first
        d = np.take_along_axis(distance, nearest, axis=1)
        result: FloatArray = (labels[nearest] * shrinkage(d)).sum(axis=1) / k
        return result

    def to_dict(self) -> dict[str, Any]:
        return {
            "samples": [[x, y, a, label] for (x, y), a, label in self.samples],
            "reward_updates": self.updates,
        }

    def load(self, data: dict[str, Any]) -> None:
        self.samples = [((int(x), int(y)), int(a), float(h)) for x, y, a, h in data["samples"]]
        self.updates = int(data["reward_updates"])


def build_reward_model(
    kind: str, features: FloatArray, cells: Sequence[Cell], learning_rate: float
) -> RewardModel:
    if kind == "linear":
        return LinearRewardModel(features, learning_rate)
    if kind == "knn":
        return NearestNeighbourModel(cells)
    raise ValueError(f"unknown reward model {kind!r}; use one of {REWARD_MODELS}")
