"""Learning curves: goals reached against steps, per condition."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import stats

from analysis.effects import CONFIDENCE
from analysis.metrics import ParticipantMetrics


@dataclass
class GoalsCurve:
    """Mean goals reached by the end of each step (step 1 … ``len(mean)``) over a condition's
    runs, with a t-interval for the mean. A run that stopped (at its goal limit) keeps its
    final count for the steps after its end."""

    condition: str
    n: int
    mean: list[float]
    low: list[float]
    high: list[float]


def goals_by_step(m: ParticipantMetrics, length: int) -> np.ndarray:
    counts = np.zeros(length, dtype=float)
    for g in m.goal_steps:
        if g < length:
            counts[g] += 1
    return np.cumsum(counts)


def goals_curve(condition: str, group: list[ParticipantMetrics], length: int) -> GoalsCurve:
    if not group:
        return GoalsCurve(condition, 0, [], [], [])
    matrix = np.array([goals_by_step(m, length) for m in group])
    mean = matrix.mean(axis=0)
    if len(group) > 1:
        half = (
            stats.t.ppf(0.5 + CONFIDENCE / 2, len(group) - 1)
            * matrix.std(axis=0, ddof=1)
            / np.sqrt(len(group))
        )
    else:
        half = np.zeros(length)
    return GoalsCurve(
        condition, len(group), mean.tolist(), (mean - half).tolist(), (mean + half).tolist()
    )
