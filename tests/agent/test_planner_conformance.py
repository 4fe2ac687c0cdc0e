"""Every registered planner keeps the ``Planner`` contract: it is built from a
``LearnerConfig``, its values have the task's shapes, a snapshot restores it exactly, and the
same inputs plan the same way twice."""

from __future__ import annotations

import json

import numpy as np
import pytest

from agent.config import LearnerConfig
from agent.features import FloatArray
from agent.gridworld import Task, TaskSpec, make_task
from agent.planners.base import Planner
from agent.planners.registry import PLANNERS, build_planner, planner_from_dict

# small budgets keep aVI-TAMER's steps short; everything else is the learner's default
BUDGETS = {"avi": {"avi_trajectories_per_step": 50, "avi_depth": 10}}


def built(algorithm: str, task: Task) -> Planner:
    config = LearnerConfig(algorithm=algorithm, gamma=0.9, **BUDGETS.get(algorithm, {}))  # type: ignore[arg-type]
    return build_planner(task, config)


def inputs(task: Task, seed: int) -> tuple[FloatArray, list[FloatArray]]:
    """A random Ĥ table and each step's tie-breaking priorities (a table, as the learner's)."""
    rng = np.random.default_rng(seed)
    H = rng.normal(size=(task.n_states, task.env_next.shape[1]))
    return H, [rng.random(H.shape) for _ in range(6)]


def walk(planner: Planner, task: Task, H: FloatArray, priorities: list[FloatArray]) -> list[int]:
    """Plan a few steps along the greedy path; the TD updates and the actions chosen."""
    trace = []
    state = task.start
    for priority in priorities:
        trace.append(planner.plan(H, state, priority))
        values = planner.action_values(H, state)
        action = int(np.argmax(values))
        trace.append(action)
        state = task.position_after(state, action)
    return trace


@pytest.fixture(params=sorted(PLANNERS))
def algorithm(request: pytest.FixtureRequest) -> str:
    return str(request.param)


@pytest.mark.parametrize("episodic", [True, False])
def test_values_have_the_tasks_shapes(algorithm: str, episodic: bool) -> None:
    task = make_task(TaskSpec(episodic=episodic))
    planner = built(algorithm, task)
    assert planner.kind == algorithm
    H, priorities = inputs(task, 1)
    updates = planner.plan(H, task.start, priorities[0])
    assert isinstance(updates, int) and updates > 0
    assert planner.action_values(H, task.start).shape == (task.env_next.shape[1],)
    V = planner.state_values(H)
    assert V.shape == (task.n_states,) and np.isfinite(V).all()


def test_a_snapshot_restores_the_planner_exactly(algorithm: str) -> None:
    task = make_task(TaskSpec())
    H, priorities = inputs(task, 2)
    planner = built(algorithm, task)
    walk(planner, task, H, priorities[:3])
    stored = json.loads(json.dumps(planner.to_dict()))  # as the database keeps it
    restored = planner_from_dict(task, stored)
    assert type(restored) is type(planner)
    assert restored.to_dict() == planner.to_dict()
    assert walk(restored, task, H, priorities[3:]) == walk(planner, task, H, priorities[3:])


def test_the_same_inputs_plan_the_same_way(algorithm: str) -> None:
    task = make_task(TaskSpec())
    H, priorities = inputs(task, 3)
    first = walk(built(algorithm, task), task, H, priorities)
    assert first == walk(built(algorithm, task), task, H, priorities)
    other_H, _ = inputs(task, 4)
    assert walk(built(algorithm, task), task, other_H, priorities) != first
