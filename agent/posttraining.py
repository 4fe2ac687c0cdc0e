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
from agent.gridworld import DOWN, UP, Cell, IntArray, Task, TaskSpec, make_task
from agent.planners import (
    Planner,
    RelativeValueIteration,
    UctValueIteration,
    ValueIteration,
    build_planner,
)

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
    weights: FloatArray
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
            np.asarray(snapshot["weights"], dtype=np.float64),
            {cell: table[i] for i, cell in enumerate(task.cells)},
        )

    def reward_table(self, task: Task) -> FloatArray:
        features = features_of(task.spec, self.config.rbf_width, self.config.bias_feature)
        return np.ascontiguousarray(features @ self.weights.T)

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


class SweepSchedule:
    """V after each step of a walk, for value iteration: its sweeps cover every state
    whatever the agent's position, so V after k steps is the same in every walk from the
    same final snapshot, and the walks of one test can share it (computed once, lazily),
    and with it the greedy action of every state."""

    def __init__(self, planner: ValueIteration, H: FloatArray) -> None:
        self.planner = planner
        self.H = H
        self.values = [planner.V.copy()]
        self.greedy: list[IntArray] = []
        self.settled = False

    def after(self, steps: int) -> FloatArray:
        while len(self.values) <= steps and not self.settled:
            self.planner.V = self.values[-1].copy()
            self.planner.plan(self.H, 0, np.zeros(self.H.shape))
            # a step that leaves V unchanged leaves it so for ever (same H, same V)
            self.settled = bool(np.array_equal(self.planner.V, self.values[-1]))
            if not self.settled:
                self.values.append(self.planner.V)
        return self.values[min(steps, len(self.values) - 1)]

    def actions_after(self, steps: int) -> IntArray:
        """The greedy action of every state after ``steps`` steps (the first of equal
        values, as ``walk_to_goal``'s argmax)."""
        self.after(steps)
        k = min(steps, len(self.values) - 1)
        while len(self.greedy) <= k:
            i = len(self.greedy)
            values = self.H + self.planner.gamma * self.values[i][self.planner.task.model_next]
            self.greedy.append(np.argmax(values, axis=1))
        return self.greedy[k]


def walks_to_goal(
    task: Task,
    schedule: SweepSchedule,
    starts: list[int],
    limit: int = STEP_LIMIT,
) -> list[int | None]:
    """``walk_to_goal`` of a value-iteration agent from several starts at once: every walk
    acts on V after the same number of steps, so all take one table's greedy actions."""
    state = np.array(starts, dtype=np.int64)
    result: list[int | None] = [None] * len(starts)
    walking = np.ones(len(starts), dtype=bool)
    for step in range(1, limit):
        action = schedule.actions_after(step - 1)[state]
        landed = task.env_next[state, action]
        arrived = walking & (landed == task.goal)
        if arrived.any():
            for i in np.flatnonzero(arrived).tolist():
                result[i] = step
            walking &= ~arrived
            if not walking.any():
                break
        state = np.where(task.terminal[landed], task.start, landed)
    return result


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
        steps = walks_to_goal(task, SweepSchedule(planner, H), starts)
        return dict(zip(cells, steps, strict=True))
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
        return walks_to_goal(task, SweepSchedule(planner, H), [task.start])[0]
    return walk_to_goal(task, H, planner, task.start)


def has_positive_circuit(task: Task, H: FloatArray) -> bool:
    """Is there a cycle of moves with net-positive Ĥ reachable from the start?

    Cycles may not pass through the water or the pit (an episode ends there), so this is
    the 001 definition in both task variants. Max-plus Floyd–Warshall on ≤ 36 states.
    """
    n = task.n_states
    best = np.full((n, n), -np.inf)
    for s in range(n):
        if task.terminal[s]:
            continue
        for a in range(H.shape[1]):
            s2 = int(task.env_next[s, a])
            if not task.terminal[s2]:
                best[s, s2] = max(best[s, s2], H[s, a])
    reach = np.isfinite(best) | np.eye(n, dtype=bool)
    for k in range(n):
        best = np.maximum(best, best[:, k : k + 1] + best[k : k + 1, :])
        reach |= reach[:, k : k + 1] & reach[k : k + 1, :]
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
