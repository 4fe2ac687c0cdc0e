"""Post-training tests of a trained agent (main paper, Figure 7) and positive circuits (001).

The agent acts in a (possibly changed) world with its final Ĥ and its own planner, planning
each step with its usual budget and learning nothing more; ties go to the lowest-numbered
action so a test has one answer.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from agent.config import LearnerConfig
from agent.features import FloatArray, state_features
from agent.gridworld import DOWN, UP, Cell, Task, TaskSpec, make_task
from agent.planners import (
    Planner,
    RelativeValueIteration,
    UctValueIteration,
    ValueIteration,
    build_planner,
)
from agent.planners.kernels import max_plus_closure, value_iteration_walks
from agent.reward_model import build_reward_model

OFF_PATH_STATES: tuple[Cell, ...] = (
    (2, 1), (3, 1), (4, 1), (2, 2), (2, 3), (3, 3), (4, 3), (2, 4), (3, 4), (4, 4),
)  # fmt: skip
BLOCKED_CELL: Cell = (5, 2)
INTO_BLOCKED: tuple[tuple[Cell, int], ...] = (((5, 1), DOWN), ((5, 3), UP))
STEP_LIMIT = 100
"""A test passes if the agent reaches the water in fewer than this many steps (000: "in less
than 100 time steps"): on step 99 it passes, on step 100 it fails."""


@functools.lru_cache(maxsize=32)
def task_of(spec: TaskSpec) -> Task:
    """The task of a spec, built once (thousands of agents of one experiment share it;
    tests only read it)."""
    return make_task(spec)


@functools.lru_cache(maxsize=32)
def features_of(spec: TaskSpec, width: Any, bias: float) -> FloatArray:
    features = state_features(task_of(spec), width, bias)
    features.setflags(write=False)
    return features


@dataclass(frozen=True)
class TrainedAgent:
    """What a final snapshot says about an agent, independent of state numbering."""

    task_spec: TaskSpec
    config: LearnerConfig
    model: dict[str, Any]
    """What Ĥ learned, as the snapshot keeps it (``agent.reward_model``: the linear model's
    weights, by feature, or k-NN's samples, by cell)."""
    values_by_cell: dict[Cell, Any]  # V(s) (VI, RVI) or the Q(s, ·) row (aVI)

    @classmethod
    def from_snapshot(cls, snapshot: dict[str, Any]) -> TrainedAgent:
        spec = TaskSpec.from_dict(snapshot["task"])
        task = task_of(spec)
        planner = snapshot["planner"]
        table = planner["Q"] if planner["kind"] == "avi" else planner["V"]
        return cls(
            spec,
            LearnerConfig.from_dict(snapshot["config"]),
            {
                key: snapshot[key]
                for key in ("weights", "samples", "reward_updates")
                if key in snapshot
            },
            {cell: table[i] for i, cell in enumerate(task.cells)},
        )

    def reward_table(self, task: Task) -> FloatArray:
        """Ĥ on ``task`` (the features of a cell are the same on every variant of the map)."""
        features = features_of(task.spec, self.config.rbf_width, self.config.bias_feature)
        if self.config.reward_model == "linear":
            weights = np.asarray(self.model["weights"], dtype=np.float64)
            return np.ascontiguousarray(features @ weights.T)
        model = build_reward_model(
            self.config.reward_model, features, list(task.cells), self.config.learning_rate
        )
        model.load(self.model)
        return model.table()

    def planner_for(self, task: Task) -> Planner:
        """The agent's planner on ``task``, starting from its final values (by cell)."""
        planner = build_planner(task, self.config)
        rows = [self.values_by_cell.get(cell) for cell in task.cells]
        if isinstance(planner, UctValueIteration):
            planner.Q = np.array(
                [r if r is not None else [0.0] * 4 for r in rows], dtype=np.float64
            )
        elif isinstance(planner, ValueIteration | RelativeValueIteration):
            planner.V = np.array([r if r is not None else 0.0 for r in rows], dtype=np.float64)
        return planner


def value_iteration_walks_to_goal(
    task: Task, H: FloatArray, planner: ValueIteration, starts: list[int], limit: int = STEP_LIMIT
) -> list[int | None]:
    """``walk_to_goal`` of a value-iteration agent from several starts at once (compiled):
    its sweeps cover every state whatever the agent's position, so the walks share V."""
    steps = value_iteration_walks(
        planner.V.copy(), H, task.model_next, task.absorbing, planner.gamma,
        planner.sweeps_per_step, task.env_next, task.terminal, task.start, task.goal,
        np.array(starts, dtype=np.int64), limit,
    )  # fmt: skip
    return [None if k < 0 else int(k) for k in steps]


def walk_to_goal(
    task: Task,
    H: FloatArray,
    planner: Planner,
    start: int,
    limit: int = STEP_LIMIT,
) -> int | None:
    """Steps the agent needs from ``start`` to the water (None: not in fewer than ``limit``)."""
    state = start
    priority = np.zeros(H.shape)  # no randomness: ties go to the lowest action
    for step in range(1, limit):
        values = planner.action_values(H, state)
        action = int(np.argmax(values))
        landed = int(task.env_next[state, action])
        if landed == task.goal:
            return step
        state = task.position_after(state, action)
        planner.plan(H, state, priority)
    return None


def off_path_test(agent: TrainedAgent) -> dict[Cell, int | None]:
    """From each of the 10 states off the optimal path: steps to the water, or None."""
    task = task_of(agent.task_spec)
    H = agent.reward_table(task)
    planner = agent.planner_for(task)
    cells = [cell for cell in OFF_PATH_STATES if cell in task.index]
    if isinstance(planner, ValueIteration):
        starts = [task.state_of(c) for c in cells]
        return dict(
            zip(cells, value_iteration_walks_to_goal(task, H, planner, starts), strict=True)
        )
    return {
        cell: walk_to_goal(task, H, agent.planner_for(task), task.state_of(cell)) for cell in cells
    }


def blocked_path_test(agent: TrainedAgent) -> int | None:
    """(5, 2) blocked and Ĥ of the two transitions that led into it set to 0: steps from S."""
    task = task_of(replace(agent.task_spec, blocked=(BLOCKED_CELL,)))
    H = agent.reward_table(task)
    for cell, action in INTO_BLOCKED:
        H[task.state_of(cell), action] = 0.0
    planner = agent.planner_for(task)
    if isinstance(planner, ValueIteration):
        return value_iteration_walks_to_goal(task, H, planner, [task.start])[0]
    return walk_to_goal(task, H, planner, task.start)


def has_positive_circuit(task: Task, H: FloatArray) -> bool:
    """Is there a cycle of moves with net-positive Ĥ reachable from the start?

    Cycles may not pass through the water or the pit (an episode ends there), so this is
    the 001 definition in both task variants. Max-plus Floyd–Warshall on ≤ 36 states.
    """
    n = task.n_states
    best = np.full((n, n), -np.inf)
    sources = np.repeat(np.arange(n), H.shape[1])
    targets = task.env_next.reshape(-1)
    moves = ~task.terminal[sources] & ~task.terminal[targets]
    np.maximum.at(best, (sources[moves], targets[moves]), H.reshape(-1)[moves])
    reach = np.isfinite(best) | np.eye(n, dtype=bool)
    max_plus_closure(best, reach)
    circuits = np.diag(best) > 1e-12
    return bool((circuits & reach[task.start]).any())


def greedy_reward_path_is_optimal(task: Task, H: FloatArray, optimal_length: int) -> bool:
    """Does following argmax Ĥ from the start reach the water in the optimal number of moves?"""
    state = task.start
    for _ in range(optimal_length):
        action = int(np.argmax(H[state]))
        landed = int(task.env_next[state, action])
        if landed == task.goal:
            return True
        if task.terminal[landed]:
            return False
        state = landed
    return False
