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
from agent.features import FloatArray, RbfExp, state_features
from agent.gridworld import (
    N_ACTIONS,
    Cell,
    IntArray,
    Task,
    TaskSpec,
    make_task,
    shortest_path_lengths,
)
from agent.planners import (
    Planner,
    RelativeValueIteration,
    UctValueIteration,
    ValueIteration,
    build_planner,
)
from agent.planners.kernels import max_plus_closure, value_iteration_walks
from agent.reward_model import build_reward_model
from agent.timing import STEP_S

OFF_PATH_STARTS = 10
"""000's off-path test starts from the 10 states off Loop-Maze's path."""
STEP_LIMIT = 100
"""A test passes if the agent reaches the water in fewer than this many steps (000: "in less
than 100 time steps"): on step 99 it passes, on step 100 it fails."""


@functools.lru_cache(maxsize=32)
def off_path_cells(spec: TaskSpec) -> tuple[Cell, ...]:
    """The states on no shortest path from the start to the water (row by row): on
    Loop-Maze the ten of 000's off-path test, (2, 1) … (4, 4). Where there are more than
    ``OFF_PATH_STARTS``, that many of them, evenly spaced in row order."""
    task = task_of(spec)
    to_goal = shortest_path_lengths(task, task.goal)
    from_start = distances_from(task, task.start)
    length = to_goal[task.start]
    on_a_path = {s for s in range(task.n_states) if from_start[s] >= 0 and to_goal[s] >= 0
                 and from_start[s] + to_goal[s] == length}  # fmt: skip
    off = [
        task.cells[s] for s in range(task.n_states) if s not in on_a_path and not task.terminal[s]
    ]
    if len(off) <= OFF_PATH_STARTS:
        return tuple(off)
    # a bigger map: 000's count of starts, spread evenly over the off-path states
    return tuple(off[i * len(off) // OFF_PATH_STARTS] for i in range(OFF_PATH_STARTS))


@functools.lru_cache(maxsize=32)
def blocked_path_setting(spec: TaskSpec) -> tuple[Cell, tuple[tuple[Cell, int], ...]] | None:
    """The cell 000's blocked-path test blocks, and the moves that led into it: of the cells
    on a shortest path (start and water excepted), the one whose blocking lengthens the way
    to the water most while leaving it reachable, the first row by row among equals. On
    Loop-Maze, (5, 2) (the way grows from 19 to 25 moves), entered from (5, 1) down and
    (5, 3) up. None if blocking no cell both lengthens the way and leaves it open."""
    task = task_of(spec)
    to_goal = shortest_path_lengths(task, task.goal)
    from_start = distances_from(task, task.start)
    length = to_goal[task.start]
    best: tuple[int, Cell] | None = None
    for s in range(task.n_states):
        cell = task.cells[s]
        if s in (task.start, task.goal) or task.terminal[s]:
            continue
        if from_start[s] < 0 or to_goal[s] < 0 or from_start[s] + to_goal[s] != length:
            continue
        blocked = task_of(replace(spec, blocked=(*spec.blocked, cell)))
        longer = int(shortest_path_lengths(blocked, blocked.goal)[blocked.start])
        if longer > length and (best is None or longer > best[0]):
            best = (longer, cell)
    if best is None:
        return None
    cell = best[1]
    target = task.state_of(cell)
    into = tuple(
        (task.cells[s], a)
        for s in range(task.n_states)
        for a in range(N_ACTIONS)
        if int(task.env_next[s, a]) == target and s != target
    )
    return cell, into


def distances_from(task: Task, source: int) -> IntArray:
    """Real moves from ``source`` to every state (-1: unreachable); an episode ends at a
    terminal state, so paths do not pass through one."""
    dist = np.full(task.n_states, -1, dtype=np.int64)
    dist[source] = 0
    frontier = [source]
    while frontier:
        following: list[int] = []
        for s in frontier:
            if task.terminal[s] and s != source:
                continue
            for a in range(N_ACTIONS):
                s2 = int(task.env_next[s, a])
                if dist[s2] < 0:
                    dist[s2] = dist[s] + 1
                    following.append(s2)
        frontier = following
    return dist


@functools.lru_cache(maxsize=32)
def task_of(spec: TaskSpec) -> Task:
    """The task of a spec, built once (thousands of agents of one experiment share it;
    tests only read it)."""
    return make_task(spec)


@functools.lru_cache(maxsize=32)
def features_of(spec: TaskSpec, width: Any, bias: float, exp: RbfExp) -> FloatArray:
    features = state_features(task_of(spec), width, bias, exp)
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
        config = self.config
        features = features_of(task.spec, config.rbf_width, config.bias_feature, config.rbf_exp)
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
        planner.sweeps_during(STEP_S), planner.order, task.env_next, task.terminal,
        task.start, task.goal, np.array(starts, dtype=np.int64), limit,
    )  # fmt: skip
    return [None if k < 0 else int(k) for k in steps]


def walk_to_goal(
    task: Task,
    H: FloatArray,
    planner: Planner,
    start: int,
    limit: int = STEP_LIMIT,
) -> int | None:
    """Steps the agent needs from ``start`` to the water (None: not in fewer than ``limit``).

    Each step is a function of the position and the planner's state alone (Ĥ is fixed and
    nothing is random), so once both are as they were on an earlier step the walk goes round
    the same loop for ever, and that loop did not reach the water: the walk ends there, with
    the None the rest of its steps would give (agents that fail a test loop within a few
    dozen steps, so failing costs a fraction of the 99 steps' planning)."""
    state = start
    priority = np.zeros(H.shape)  # no randomness: ties go to the lowest action
    seen: set[tuple[int, bytes]] = set()
    for step in range(1, limit):
        situation = (state, planner.planning_state())
        if situation in seen:
            return None
        seen.add(situation)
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
    cells = list(off_path_cells(agent.task_spec))
    if isinstance(planner, ValueIteration):
        starts = [task.state_of(c) for c in cells]
        return dict(
            zip(cells, value_iteration_walks_to_goal(task, H, planner, starts), strict=True)
        )
    return {
        cell: walk_to_goal(task, H, agent.planner_for(task), task.state_of(cell)) for cell in cells
    }


def blocked_path_test(agent: TrainedAgent) -> int | None:
    """A cell of the path blocked (``blocked_path_setting``: (5, 2) on Loop-Maze) and Ĥ of
    the transitions that led into it set to 0: steps from S, or None (also when the map has
    no cell to block: ``blocked_path_setting``)."""
    setting = blocked_path_setting(agent.task_spec)
    if setting is None:
        return None
    blocked_cell, into_blocked = setting
    task = task_of(replace(agent.task_spec, blocked=(*agent.task_spec.blocked, blocked_cell)))
    H = agent.reward_table(task)
    for cell, action in into_blocked:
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
