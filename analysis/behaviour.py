"""How far each agent learned the experiment's target behaviour (``agent.behaviours``): the
agreement of its greedy policy with the behaviour's wanted moves, every ``EVERY`` steps of
training, from a replay of the logged run (the run's own learner, put through the logged
moves), and per condition the mean curve with a 95 % t-interval."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import stats

from agent.behaviours import agreement
from agent.engine import RunSpec
from agent.gridworld import make_task
from agent.learner import Learner
from agent.replay import drive_logged_moves
from analysis.effects import CONFIDENCE

EVERY = 10
"""Steps between two measurements of a run's agreement."""


@dataclass
class RunAgreement:
    by_step: list[float]
    """After steps EVERY, 2·EVERY, …"""
    final: float
    """When the run ended (its last samples learned)."""


def agreement_by_step(
    run: dict[str, Any], steps: list[dict[str, Any]], presses: list[dict[str, Any]]
) -> RunAgreement | None:
    """The run's agreement with its task's target behaviour over training; None if the task
    has none."""
    spec = RunSpec.from_dict(run["run_spec"])
    behaviour = spec.task.behaviour
    if behaviour is None:
        return None
    task = make_task(spec.task)
    learner = Learner(task, spec.learner, run["seed"], spec.timing)

    def measured() -> float:
        return agreement(behaviour, lambda cell: learner.greedy_actions(task.state_of(cell)))

    curve: list[float] = []
    for taken, _ in enumerate(drive_logged_moves(task, [learner], steps, presses), start=1):
        if taken % EVERY == 0:
            curve.append(measured())
    learner.finish(run.get("end_participant_time"))
    return RunAgreement(curve, measured())


@dataclass
class AgreementCurve:
    """A condition's mean agreement after every ``EVERY`` steps (a run that ended keeps its
    last value), with a t-interval; ``final`` is each run's agreement at its end."""

    condition: str
    n: int
    steps: list[int]
    mean: list[float]
    low: list[float]
    high: list[float]
    final: list[float]


def agreement_curve(condition: str, runs: list[RunAgreement]) -> AgreementCurve:
    curves = [r.by_step or [r.final] for r in runs]
    if not curves:
        return AgreementCurve(condition, 0, [], [], [], [], [])
    length = max(len(c) for c in curves)
    matrix = np.array([c + [c[-1]] * (length - len(c)) for c in curves])
    mean = matrix.mean(axis=0)
    half = np.zeros(length)
    if len(curves) > 1:
        t = stats.t.ppf(0.5 + CONFIDENCE / 2, len(curves) - 1)
        half = t * matrix.std(axis=0, ddof=1) / np.sqrt(len(curves))
    return AgreementCurve(
        condition,
        len(curves),
        [EVERY * (i + 1) for i in range(length)],
        mean.tolist(),
        np.clip(mean - half, 0.0, 1.0).tolist(),  # an agreement is a share
        np.clip(mean + half, 0.0, 1.0).tolist(),
        [r.final for r in runs],
    )
