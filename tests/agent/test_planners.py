"""Planners against independent references: linear Bellman solves and brute force."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from agent.features import FloatArray
from agent.gridworld import DOWN, LEFT, RIGHT, UP, Task, TaskSpec, make_task
from agent.planners import RelativeValueIteration, UctValueIteration, ValueIteration
from agent.planners.kernels import root_tries, uct_planning, uct_workspace
from agent.planners.uct import UcbAtGammaOne, UcbConstant, scratch_workspace, ucb_constant_value
from tests.agent.tasks import tiny_task


def counted_vi(task: Task, gamma: float, sweeps: int) -> ValueIteration:
    """VI-TAMER's planner with a count of row-by-row sweeps a step: what these references
    compare with."""
    return ValueIteration(task, gamma, sweeps, sweep_interval_s=None, order="rows")


def uct(
    task: Task,
    gamma: float,
    trajectories: int | None = 1000,
    *,
    depth: int = 40,
    ucb_constant: UcbConstant = "code",
    at_gamma_one: UcbAtGammaOne = "least-tried",
    updates_per_step: int | None = None,
) -> UctValueIteration:
    """aVI-TAMER's planner with the settings these tests vary and the rest as they need it
    (least-tried at γ = 1: a pick that the brute-force references can follow)."""
    return UctValueIteration(
        task,
        gamma,
        trajectories,
        depth,
        ucb_constant,
        at_gamma_one=at_gamma_one,
        updates_per_step=updates_per_step,
    )


def policy_values(task: Task, H: FloatArray, gamma: float, policy: tuple[int, ...]) -> FloatArray:
    """Solve (I − γ P_π) V = r_π, with V = 0 at absorbing states."""
    n = task.n_states
    P = np.zeros((n, n))
    r = np.zeros(n)
    for s, a in enumerate(policy):
        if task.absorbing[s]:
            continue
        P[s, task.model_next[s, a]] = 1.0
        r[s] = H[s, a]
    return np.asarray(np.linalg.solve(np.eye(n) - gamma * P, r), dtype=np.float64)


def greedy(
    planner: ValueIteration | RelativeValueIteration | UctValueIteration, H: FloatArray, s: int
) -> int:
    return int(np.argmax(planner.action_values(H, s)))


@pytest.mark.parametrize("episodic", [True, False])
def test_vi_converges_to_the_bellman_solution_of_its_greedy_policy(episodic: bool) -> None:
    task = tiny_task(episodic)
    H = np.random.default_rng(1).normal(size=(task.n_states, 4))
    planner = counted_vi(task, 0.9, 2000)
    planner.plan(H, task.start, H)
    policy = tuple(greedy(planner, H, s) for s in range(task.n_states))
    np.testing.assert_allclose(planner.V, policy_values(task, H, 0.9, policy), atol=1e-9)


@pytest.mark.parametrize("episodic", [True, False])
def test_vi_policy_is_optimal_by_brute_force_over_all_policies(episodic: bool) -> None:
    task = tiny_task(episodic)
    H = np.random.default_rng(2).normal(size=(task.n_states, 4))
    planner = counted_vi(task, 0.8, 2000)
    planner.plan(H, task.start, H)
    best = np.max(
        [policy_values(task, H, 0.8, p) for p in itertools.product(range(4), repeat=task.n_states)],
        axis=0,
    )
    np.testing.assert_allclose(planner.V, best, atol=1e-9)


def test_vi_sweeps_are_in_place() -> None:
    # Chain S(0,0) → (1,0) → G(2,0) in the tiny map: H pays 1 only for entering G.
    task = tiny_task(episodic=True)
    H = np.zeros((task.n_states, 4))
    H[task.state_of((1, 0)), RIGHT] = 1.0
    planner = counted_vi(task, 0.5, 1)
    planner.plan(H, task.start, H)
    # (1,0) comes after (0,0) in sweep order, so one sweep reaches (1,0) only ...
    assert planner.V[task.state_of((1, 0))] == 1.0
    assert planner.V[task.start] == 0.0
    # ... while (1,1), swept after (1,0), already sees its new value: up from (1,1) → 0.5
    assert planner.V[task.state_of((1, 1))] == 0.5


def loop_maze_reward(goal_reward: float) -> tuple[Task, Task, FloatArray]:
    """Ĥ paying +1 on the circuit (2,5) ⇄ (3,5) and ``goal_reward`` for entering the water."""
    episodic, continuing = make_task(TaskSpec(episodic=True)), make_task(TaskSpec())
    H = np.zeros((30, 4))
    H[episodic.state_of((2, 5)), RIGHT] = 1.0
    H[episodic.state_of((3, 5)), LEFT] = 1.0
    H[episodic.state_of((5, 1)), UP] = goal_reward
    return episodic, continuing, H


def goals_reached(task: Task, planner: ValueIteration, H: FloatArray, steps: int) -> int:
    s, goals = task.start, 0
    for _ in range(steps):
        a = greedy(planner, H, s)
        goals += int(task.env_next[s, a]) == task.goal
        s = task.position_after(s, a)
        planner.plan(H, s, H)
    return goals


def test_positive_circuit_keeps_episodic_gamma_1_from_the_goal() -> None:
    episodic, _, H = loop_maze_reward(goal_reward=0.5)
    assert (
        goals_reached(
            episodic,
            counted_vi(episodic, 1.0, 40),
            H,
            1000,
        )
        == 0
    )


def test_gamma_0_follows_h_greedily() -> None:
    episodic, _, H = loop_maze_reward(goal_reward=0.5)
    planner = counted_vi(episodic, 0.0, 40)
    planner.plan(H, episodic.start, H)
    assert greedy(planner, H, episodic.state_of((2, 5))) == RIGHT
    assert greedy(planner, H, episodic.state_of((3, 5))) == LEFT
    assert greedy(planner, H, episodic.state_of((5, 1))) == UP


def test_continuing_task_reaches_goal_when_it_pays_more_per_step_than_the_loop() -> None:
    _, continuing, H = loop_maze_reward(goal_reward=28.5)  # (28.5 + 1) / 19 > 1 per step
    assert (
        goals_reached(
            continuing,
            counted_vi(continuing, 0.99, 40),
            H,
            400,
        )
        >= 10
    )
    _, continuing, H = loop_maze_reward(goal_reward=5.0)  # (5 + 1) / 19 < 1: the loop wins
    assert (
        goals_reached(
            continuing,
            counted_vi(continuing, 0.99, 40),
            H,
            400,
        )
        <= 1
    )


def test_gamma_1_values_grow_but_stay_finite_over_a_long_session() -> None:
    episodic, _, H = loop_maze_reward(goal_reward=0.5)
    planner = counted_vi(episodic, 1.0, 40)
    for _ in range(450):
        planner.plan(H * 10, episodic.start, H)
    assert np.isfinite(planner.V).all() and planner.V.max() > 1000


def test_avi_with_a_large_budget_matches_vi_at_the_root() -> None:
    task = tiny_task(episodic=True)
    H = np.random.default_rng(4).normal(size=(task.n_states, 4))
    vi = counted_vi(task, 0.9, 2000)
    vi.plan(H, task.start, H)
    avi = uct(task, 0.9, 125, ucb_constant="paper")
    priority = np.random.default_rng(5).random(H.shape)
    for _ in range(40):
        avi.plan(H, task.start, priority)
        assert avi.last_trajectories == 125
    np.testing.assert_allclose(avi.Q[task.start], vi.action_values(H, task.start), atol=1e-8)
    assert avi.state_values(H)[task.start] == pytest.approx(vi.V[task.start], abs=1e-8)


@pytest.mark.parametrize("budget", [1, 7, 40, 589, 1000])
def test_avi_runs_exactly_its_budget_of_full_depth_trajectories(budget: int) -> None:
    task = make_task(TaskSpec())  # continuing: no absorbing state, every trajectory is 40 long
    assert not task.absorbing.any()
    H = np.random.default_rng(6).normal(size=(30, 4))
    avi = uct(task, 0.99, budget)
    assert avi.plan(H, task.start, np.random.default_rng(7).random(H.shape)) == 40 * budget
    assert avi.last_trajectories == budget


def test_avi_trajectories_end_at_an_absorbing_state() -> None:
    task = tiny_task(episodic=True)
    next_to_water = task.state_of((1, 0))
    H = np.zeros((task.n_states, 4))
    priority = np.zeros(H.shape)
    priority[:, RIGHT] = 1.0  # untried actions tie at Q = 0: the roll-out goes right, to water
    avi = uct(task, 0.5, 1, depth=10)
    assert avi.plan(H, next_to_water, priority) == 1
    assert avi.last_trajectories == 1


@pytest.mark.parametrize("budget", [1, 7, 40, 41, 1000, 4800])
def test_a_stored_update_budget_performs_exactly_that_many_td_updates(budget: int) -> None:
    task = make_task(TaskSpec())
    H = np.random.default_rng(6).normal(size=(30, 4))
    avi = uct(task, 0.99, None, ucb_constant="paper", updates_per_step=budget)
    assert avi.plan(H, task.start, np.random.default_rng(7).random(H.shape)) == budget
    assert avi.last_trajectories == -(-budget // 40)  # the last one cut short


def test_a_planner_takes_one_budget() -> None:
    task = make_task(TaskSpec())
    with pytest.raises(ValueError):
        uct(task, 0.99, 10, updates_per_step=400)
    with pytest.raises(ValueError):
        uct(task, 0.99, None)


def test_avi_backup_is_reward_plus_discounted_max_and_zero_beyond_absorbing() -> None:
    task = tiny_task(episodic=True)
    H = np.zeros((task.n_states, 4))
    H[task.state_of((1, 0)), RIGHT] = 2.0  # into the water
    avi = uct(task, 0.5, 1, depth=1)
    priority = np.zeros(H.shape)
    priority[task.state_of((1, 0)), RIGHT] = 1.0  # untried actions tie at Q = 0
    avi.plan(H, task.state_of((1, 0)), priority)
    assert avi.Q[task.state_of((1, 0)), RIGHT] == 2.0
    assert avi.Q.sum() == 2.0


def test_avi_tries_untried_actions_first() -> None:
    task = make_task(TaskSpec())
    H = np.zeros((30, 4))
    H[task.start] = [1.0, 2.0, 3.0, 4.0]
    avi = uct(task, 0.0, 4, depth=1)
    avi.plan(H, task.start, np.random.default_rng(0).random(H.shape))
    # four one-step trajectories from the root: every action once (UCB alone would repeat 4)
    np.testing.assert_array_equal(avi.Q[task.start], [1.0, 2.0, 3.0, 4.0])


def test_code_ucb_constant_is_2_10_over_1_minus_gamma_and_the_default() -> None:
    task = make_task(TaskSpec())
    assert uct(task, 0.99).c == pytest.approx(2000.0)
    assert uct(task, 0.9, ucb_constant="code").c == pytest.approx(200.0)
    assert uct(task, 0.99, ucb_constant="paper").c == 1.0
    assert uct(task, 1.0).c == math.inf
    with pytest.raises(ValueError):
        uct(task, 0.99, ucb_constant=-1.0)


def root_visits(gamma: float, ucb_constant: UcbConstant, trajectories: int) -> list[float]:
    """How often each action was taken at the root by depth-1 trajectories, where action
    ``right`` has by far the best Ĥ."""
    task = make_task(TaskSpec())
    H = np.zeros((30, 4))
    H[task.start, RIGHT] = 10.0
    work = uct_workspace(trajectories + 1, 1)
    c = ucb_constant_value(ucb_constant, gamma)
    Q = np.zeros((30, 4))
    uct_planning(
        Q,
        H,
        task.model_next,
        task.absorbing,
        gamma,
        task.start,
        trajectories,
        10**9,
        1,
        c,
        np.zeros((30, 4)),
        work,
    )
    return [float(n) for n in root_tries(work)]


def test_at_gamma_1_the_code_constant_tries_the_least_tried_action() -> None:
    # c → ∞: after each action once, every round gives each action one more try
    assert root_visits(1.0, "code", 12) == [3.0, 3.0, 3.0, 3.0]
    # c = 1: the best action (Q = 10 after its first try) takes nearly every later trajectory
    visits = root_visits(1.0, "paper", 12)
    assert visits[RIGHT] == 9.0 and sum(visits) == 12.0


def test_at_gamma_1_the_codes_infinite_bonuses_pick_uniformly_at_every_visit() -> None:
    """Every bonus infinite: the code picks among all four at random each time, so the root's
    tries after 1,000 trajectories are multinomial(1000, 1/4), not a round robin; the picks
    come from the step's priorities, so the same priorities plan the same."""
    task = make_task(TaskSpec())
    H = np.random.default_rng(1).normal(size=(30, 4))
    priority = np.random.default_rng(7).random(H.shape)
    tries = {}
    for rule in ("uniform", "least-tried"):
        planner = uct(task, 1.0, 1000, at_gamma_one=rule)
        planner.plan(H, task.start, priority)
        tries[rule] = [int(n) for n in root_tries(scratch_workspace(planner._nodes, 40))]
        again = uct(task, 1.0, 1000, at_gamma_one=rule)
        again.plan(H, task.start, priority)
        np.testing.assert_array_equal(again.Q, planner.Q)
    assert tries["least-tried"] == [250] * 4
    assert tries["uniform"] != [250] * 4 and sum(tries["uniform"]) == 1000
    assert all(200 < n < 300 for n in tries["uniform"])  # 3.6 standard deviations each side


def test_a_large_ucb_constant_spreads_trajectories_over_actions() -> None:
    # γ = 0 keeps Q = Ĥ; bonuses 2,000·sqrt(ln n / n_a) (the code's c at γ = 0.99) change by
    # about 2.5 a visit near n_a = 100, so a Q gap of 10 is worth about 4 visits
    visits = root_visits(0.0, 2000.0, 400)
    assert max(visits) - min(visits) <= 0.05 * 400
    assert root_visits(0.0, "paper", 400)[RIGHT] > 390


def best_average_reward(task: Task, H: FloatArray) -> float:
    """Brute force: the best gain from the start over all deterministic policies."""
    best = -np.inf
    for policy in itertools.product(range(4), repeat=task.n_states):
        seen: dict[int, int] = {}
        rewards: list[float] = []
        s = task.start
        while s not in seen:
            seen[s] = len(rewards)
            rewards.append(H[s, policy[s]])
            s = int(task.model_next[s, policy[s]])
        cycle = rewards[seen[s] :]
        best = max(best, sum(cycle) / len(cycle))
    return float(best)


def test_rvi_finds_the_best_average_reward_by_brute_force() -> None:
    task = tiny_task(episodic=False)
    H = np.random.default_rng(8).normal(size=(task.n_states, 4))
    planner = RelativeValueIteration(task, 3000, 0.5)
    planner.plan(H, task.start, H)
    gain = best_average_reward(task, H)
    assert planner.gain == pytest.approx(gain, abs=1e-8)
    # the bias satisfies the average-reward Bellman equation h + ρ = max_a Ĥ + h(T)
    backup = np.max(H + planner.V[task.model_next], axis=1)
    np.testing.assert_allclose(planner.V + gain, backup, atol=1e-8)
    assert planner.V[task.start] == 0.0


def test_rvi_values_stay_finite_with_all_positive_reward() -> None:
    task = make_task(TaskSpec())
    H = np.abs(np.random.default_rng(9).normal(size=(30, 4))) + 1.0
    planner = RelativeValueIteration(task, 40, 0.5)
    for _ in range(450):
        planner.plan(H, task.start, H)
    assert np.isfinite(planner.V).all() and np.abs(planner.V).max() < 1e3


def test_rvi_policy_on_loop_maze_prefers_the_better_circuit() -> None:
    _, continuing, H = loop_maze_reward(goal_reward=28.5)
    planner = RelativeValueIteration(continuing, 5000, 0.5)
    planner.plan(H, continuing.start, H)
    assert planner.gain == pytest.approx(29.5 / 19, rel=1e-6)
    assert greedy(planner, H, continuing.start) == LEFT
    assert greedy(planner, H, continuing.state_of((5, 1))) == UP
    assert greedy(planner, H, continuing.state_of((0, 2))) == DOWN


def test_every_algorithm_has_a_planner_of_its_kind() -> None:
    from agent.config import ALGORITHMS, LearnerConfig
    from agent.planners.registry import PLANNERS, build_planner

    assert tuple(PLANNERS) == ALGORITHMS
    task = make_task(TaskSpec())
    for name, entry in PLANNERS.items():
        planner = build_planner(task, LearnerConfig(algorithm=name))  # type: ignore[arg-type]
        assert isinstance(planner, entry.planner) and planner.kind == name
