from __future__ import annotations

import numpy as np

from agent.config import LearnerConfig
from agent.gridworld import DOWN, LEFT, RIGHT, UP, Task, TaskSpec, make_task, optimal_actions
from agent.learner import Learner
from agent.planners import Planner, RelativeValueIteration, UctValueIteration, ValueIteration
from agent.posttraining import (
    STEP_LIMIT,
    TrainedAgent,
    blocked_path_setting,
    blocked_path_test,
    greedy_reward_path_is_optimal,
    has_positive_circuit,
    off_path_cells,
    off_path_test,
    value_iteration_walks_to_goal,
    walk_to_goal,
)
from agent.reward_model import LinearRewardModel


def shaped_reward(task: Task, good: float = 1.0, bad: float = -1.0) -> np.ndarray:
    best = optimal_actions(task)
    H = np.full((task.n_states, 4), bad)
    for s, actions in enumerate(best):
        H[s, actions] = good
    return H


def test_positive_circuit_found_only_when_a_cycle_nets_positive(loop_maze: Task) -> None:
    H = np.full((30, 4), -1.0)
    assert not has_positive_circuit(loop_maze, H)
    H[loop_maze.state_of((2, 5)), RIGHT] = 3.0  # (2,5) → (3,5) → back: +3 − 1 > 0
    assert has_positive_circuit(loop_maze, H)
    H[loop_maze.state_of((2, 5)), RIGHT] = 0.5  # +0.5 − 1 < 0
    assert not has_positive_circuit(loop_maze, H)
    H[loop_maze.state_of((4, 0)), UP] = 0.1  # a bump into the edge is a one-step circuit
    assert has_positive_circuit(loop_maze, H)


def test_circuits_through_the_goal_do_not_count() -> None:
    task = make_task(TaskSpec())
    H = np.full((30, 4), -1.0)
    H[task.state_of((5, 1)), UP] = 100.0  # into the water: the episode ends there
    assert not has_positive_circuit(task, H)


def test_greedy_reward_path(loop_maze: Task) -> None:
    H = shaped_reward(loop_maze)
    assert greedy_reward_path_is_optimal(loop_maze, H, 19)
    H[loop_maze.start, LEFT] = -5.0
    assert not greedy_reward_path_is_optimal(loop_maze, H, 19)


def agent_with_reward(
    H_target: np.ndarray, spec: TaskSpec, gamma: float, algorithm: str = "vi"
) -> TrainedAgent:
    """Fit Ĥ's weights to a table by least squares (the RBF model can represent it closely)."""
    task = make_task(spec)
    learner = Learner(task, LearnerConfig(algorithm=algorithm, gamma=gamma, rbf_width="paper"), 0)  # type: ignore[arg-type]
    phi = learner.features
    assert isinstance(learner.model, LinearRewardModel)
    for a in range(4):
        learner.model.weights[a] = np.linalg.lstsq(phi, H_target[:, a], rcond=None)[0]
    return TrainedAgent.from_snapshot(learner.snapshot())


def test_agent_shaped_towards_the_goal_passes_the_off_path_test(loop_maze: Task) -> None:
    agent = agent_with_reward(shaped_reward(loop_maze), TaskSpec(), gamma=0.0)
    results = off_path_test(agent)
    assert set(results) == set(off_path_cells(TaskSpec()))
    assert all(steps is not None and steps < 100 for steps in results.values())


def test_myopic_agent_fails_the_blocked_path_but_a_planner_passes() -> None:
    task = make_task(TaskSpec())
    H = shaped_reward(task, good=0.2, bad=-1.0)
    H[task.state_of((5, 1)), UP] = 5.0  # the water pays well
    # γ = 0 follows Ĥ into the wall where (5, 2) was, forever; γ = 0.9 plans around it
    assert blocked_path_test(agent_with_reward(H, TaskSpec(), gamma=0.0)) is None
    steps = blocked_path_test(agent_with_reward(H, TaskSpec(), gamma=0.9))
    assert steps is not None and 25 <= steps < 100


class WaitThenGo:
    """A stand-in planner: from (5, 1), below the water, bumps into the right-hand border
    (RIGHT stays put) until its ``go_on``-th step, then moves UP, into the water."""

    kind = "stub"
    heavy = False

    def __init__(self, go_on: int) -> None:
        self.go_on = go_on
        self.asked = 0

    def action_values(self, H: np.ndarray, state: int) -> np.ndarray:
        self.asked += 1
        preferred: np.ndarray = np.eye(4)[UP if self.asked >= self.go_on else RIGHT]
        return preferred

    def plan(self, H: np.ndarray, state: int, priority: np.ndarray) -> int:
        return 0

    def planning_state(self) -> bytes:
        return self.asked.to_bytes(8, "little")  # what its next move depends on


class Bumper(WaitThenGo):
    """Bumps into the border for ever, its state never changing."""

    def __init__(self) -> None:
        super().__init__(go_on=10**6)

    def planning_state(self) -> bytes:
        return b""


def test_reaching_the_water_on_step_99_passes_and_on_step_100_fails(loop_maze: Task) -> None:
    # 000: "reach the goal in less than 100 time steps"
    H = np.zeros((30, 4))
    below_water = loop_maze.state_of((5, 1))
    assert walk_to_goal(loop_maze, H, WaitThenGo(1), below_water) == 1  # type: ignore[arg-type]
    assert walk_to_goal(loop_maze, H, WaitThenGo(99), below_water) == 99  # type: ignore[arg-type]
    assert walk_to_goal(loop_maze, H, WaitThenGo(100), below_water) is None  # type: ignore[arg-type]


def test_a_walk_back_where_it_was_in_the_same_planner_state_ends_at_once(loop_maze: Task) -> None:
    H = np.zeros((30, 4))
    bumper = Bumper()
    assert walk_to_goal(loop_maze, H, bumper, loop_maze.state_of((5, 1))) is None  # type: ignore[arg-type]
    assert bumper.asked == 1  # the second step found the first's position and state


def walk_every_step(task: Task, H: np.ndarray, planner: Planner, start: int) -> int | None:
    """``walk_to_goal`` by its definition: every step planned, up to the limit."""
    state = start
    priority = np.zeros(H.shape)
    for step in range(1, STEP_LIMIT):
        action = int(np.argmax(planner.action_values(H, state)))
        if int(task.env_next[state, action]) == task.goal:
            return step
        state = task.position_after(state, action)
        planner.plan(H, state, priority)
    return None


def planner_of(task: Task, kind: str, values: np.ndarray) -> Planner:
    """aVI-TAMER (a small budget) or RVI-TAMER, from ``values`` (Q, or V its first column)."""
    if kind == "rvi":
        rvi = RelativeValueIteration(task, 10, 0.5)
        rvi.V = values[:, 0].copy()
        return rvi
    uct = UctValueIteration(task, 0.99, 50, 40, "code", at_gamma_one="uniform")
    uct.Q = values.copy()
    return uct


class CountedPlans:
    """A planner whose plans are counted."""

    def __init__(self, planner: Planner) -> None:
        self.planner = planner
        self.plans = 0

    def plan(self, H: np.ndarray, state: int, priority: np.ndarray) -> int:
        self.plans += 1
        return self.planner.plan(H, state, priority)

    def action_values(self, H: np.ndarray, state: int) -> np.ndarray:
        return self.planner.action_values(H, state)

    def planning_state(self) -> bytes:
        return self.planner.planning_state()


def test_walks_that_end_on_a_repeat_give_what_every_step_would() -> None:
    """aVI-TAMER and RVI-TAMER agents of random Ĥ and values: the same answer as a walk that
    plans all its steps, and failing walks cut short."""
    rng = np.random.default_rng(12)
    outcomes: set[bool] = set()
    plans_saved = 0
    for episodic in (False, True):
        task = make_task(TaskSpec(episodic=episodic))
        starts = [task.state_of(c) for c in off_path_cells(TaskSpec())]
        for trial in range(16):
            H = rng.normal(0.0, 1.0, size=(task.n_states, 4)) + 0.8 * shaped_reward(task)
            values = rng.normal(0.0, 3.0, size=(task.n_states, 4))
            kind, start = ("avi", "rvi")[trial % 2], starts[trial % len(starts)]
            counted = CountedPlans(planner_of(task, kind, values))
            steps = walk_to_goal(task, H, counted, start)  # type: ignore[arg-type]
            assert steps == walk_every_step(task, H, planner_of(task, kind, values), start)
            outcomes.add(steps is None)
            if steps is None:
                plans_saved += STEP_LIMIT - 1 - counted.plans
    assert outcomes == {True, False}
    assert plans_saved > 0


def numpy_positive_circuit(task: Task, H: np.ndarray) -> bool:
    """The whole-matrix (numpy) max-plus closure, as a reference for the compiled one."""
    n = task.n_states
    best = np.full((n, n), -np.inf)
    for s in range(n):
        for a in range(4):
            s2 = int(task.env_next[s, a])
            if not task.terminal[s] and not task.terminal[s2]:
                best[s, s2] = max(best[s, s2], H[s, a])
    reach = np.isfinite(best) | np.eye(n, dtype=bool)
    for k in range(n):
        best = np.maximum(best, best[:, k : k + 1] + best[k : k + 1, :])
        reach |= reach[:, k : k + 1] & reach[k : k + 1, :]
    return bool(((np.diag(best) > 1e-12) & reach[task.start]).any())


def test_compiled_positive_circuit_equals_the_whole_matrix_closure() -> None:
    rng = np.random.default_rng(3)
    found = set()
    for episodic in (False, True):
        task = make_task(TaskSpec(episodic=episodic, pit=episodic))
        for _ in range(200):
            H = rng.normal(-0.6, 0.5, size=(task.n_states, 4))
            expected = numpy_positive_circuit(task, H)
            found.add(expected)
            assert has_positive_circuit(task, H) == expected
    assert found == {True, False}  # both answers were exercised


def test_shared_value_iteration_walks_equal_one_walk_at_a_time() -> None:
    """The compiled walks (all starts sharing V) take the very steps of ``walk_to_goal``
    with a planner of its own per start."""
    rng = np.random.default_rng(8)
    outcomes = set()
    for episodic in (False, True):
        task = make_task(TaskSpec(episodic=episodic))
        starts = [task.state_of(c) for c in off_path_cells(TaskSpec())] + [task.start]
        for trial in range(30):
            H = rng.normal(0.0, 1.0, size=(task.n_states, 4)) + 0.8 * shaped_reward(task)
            gamma = (0.0, 0.7, 0.9, 0.99)[trial % 4]
            planner = ValueIteration(task, gamma, 40, sweep_interval_s=None, order="rows")
            planner.V = rng.normal(0.0, 3.0, size=task.n_states)
            shared = value_iteration_walks_to_goal(task, H, planner, starts)
            for start, steps in zip(starts, shared, strict=True):
                alone = ValueIteration(task, gamma, 40, sweep_interval_s=None, order="rows")
                alone.V = planner.V.copy()
                assert walk_to_goal(task, H, alone, start) == steps
                outcomes.add(steps is None)
    assert outcomes == {True, False}


def test_the_papers_cells_are_what_the_rule_finds_on_loop_maze() -> None:
    """000's ten off-path states and its blocked cell (5, 2), entered from (5, 1) down and
    (5, 3) up, found from Loop-Maze's shortest paths; on another map, its own."""
    assert off_path_cells(TaskSpec()) == (
        (2, 1), (3, 1), (4, 1), (2, 2), (2, 3), (3, 3), (4, 3), (2, 4), (3, 4), (4, 4),
    )  # fmt: skip
    assert blocked_path_setting(TaskSpec()) == ((5, 2), (((5, 1), DOWN), ((5, 3), UP)))
    corridor = TaskSpec(
        map_name="corridor", map_text="+---+---+---+\n| S   .   G |\n+---+---+---+\n"
    )
    assert off_path_cells(corridor) == ()
    assert blocked_path_setting(corridor) is None  # blocking (1, 0) cuts the water off
