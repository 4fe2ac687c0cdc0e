"""aVI-TAMER's planning kernel against a plain reading of its definition.

``reference_planning`` is UCT planning as ``UctValueIteration`` documents it, written without
any of the kernel's devices: a node object for every node, made when first reached; every
maximum read from memory. On random deterministic worlds (absorbing states included) the
kernel must leave the same Q, bit for bit, with the same counts of updates, trajectories
and tries at the root, for each kind of budget and UCB constant.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pytest

from agent.planners.kernels import root_tries, uct_planning, uct_workspace


@dataclass
class Node:
    state: int
    visits: int = 0
    tries: list[int] = field(default_factory=lambda: [0, 0, 0, 0])
    children: dict[int, Node] = field(default_factory=dict)


def choose(node: Node, Q: np.ndarray, priority: np.ndarray, c: float) -> int:
    s = node.state
    actions = range(4)
    untried = [a for a in actions if node.tries[a] == 0]
    if untried:  # untried actions first, the best by Q; ties by priority, then the first
        return max(untried, key=lambda a: (Q[s, a], priority[s, a]))
    if math.isinf(c):  # the limit of UCB: the least tried, then by Q, then by priority
        return max(actions, key=lambda a: (-node.tries[a], Q[s, a], priority[s, a]))
    return max(
        actions,
        key=lambda a: (
            Q[s, a] + c * math.sqrt(math.log(node.visits) / node.tries[a]),
            priority[s, a],
        ),
    )


def reference_planning(
    Q: np.ndarray,
    H: np.ndarray,
    T: np.ndarray,
    absorbing: np.ndarray,
    gamma: float,
    root: int,
    max_trajectories: int,
    max_updates: int,
    depth: int,
    c: float,
    priority: np.ndarray,
) -> tuple[int, int, list[int]]:
    tree = Node(root)
    updates = trajectories = 0
    if absorbing[root]:
        return 0, 0, tree.tries
    while updates < max_updates and trajectories < max_trajectories:
        node, path = tree, list[tuple[int, int]]()
        while len(path) < min(depth, max_updates - updates) and not absorbing[node.state]:
            a = choose(node, Q, priority, c)
            node.visits += 1
            node.tries[a] += 1
            path.append((node.state, a))
            node = node.children.setdefault(a, Node(int(T[node.state, a])))
        for s, a in reversed(path):
            s2 = T[s, a]
            Q[s, a] = H[s, a] + gamma * (0.0 if absorbing[s2] else max(Q[s2]))
        updates += len(path)
        trajectories += 1
    return updates, trajectories, tree.tries


def random_world(rng: np.random.Generator, n_states: int) -> tuple[np.ndarray, np.ndarray]:
    T = rng.integers(0, n_states, size=(n_states, 4))
    T[:, 0] = np.arange(n_states)  # a move into a wall stays put, as on the grid
    absorbing = rng.random(n_states) < 0.1
    return T, absorbing


@pytest.mark.parametrize("c", [1.0, 2000.0, math.inf])
@pytest.mark.parametrize("budget", ["trajectories", "updates"])
def test_the_kernel_plans_as_the_definition_says(c: float, budget: str) -> None:
    rng = np.random.default_rng(int(c) % 97 if math.isfinite(c) else 5)
    for trial in range(12):
        n_states = int(rng.integers(4, 31))
        T, absorbing = random_world(rng, n_states)
        root = int(rng.integers(n_states))
        # values of a few levels, so Q and priorities tie often, as Ĥ and they do on the grid
        H = rng.integers(-2, 3, size=(n_states, 4)) * 0.5
        Q0 = rng.integers(-1, 2, size=(n_states, 4)) * 0.25
        priority = rng.integers(0, 3, size=(n_states, 4)) / 3.0
        gamma = [0.0, 0.5, 0.99, 1.0][trial % 4]
        depth = int(rng.integers(1, 41))
        if budget == "trajectories":
            most_trajectories, most_updates = int(rng.integers(1, 300)), 2**62
            nodes = most_trajectories * depth + 1
        else:
            most_trajectories, most_updates = 2**62, int(rng.integers(1, 3000))
            nodes = most_updates + 1
        expected_Q = Q0.copy()
        expected = reference_planning(
            expected_Q, H, T, absorbing, gamma, root,
            most_trajectories, most_updates, depth, c, priority,
        )  # fmt: skip
        Q = Q0.copy()
        work = uct_workspace(nodes, depth)
        updates, trajectories = uct_planning(
            Q, H, T, absorbing, gamma, root, most_trajectories, most_updates, depth, c,
            priority, work,
        )  # fmt: skip
        assert (updates, trajectories) == expected[:2]
        assert Q.tobytes() == expected_Q.tobytes()
        if not absorbing[root]:
            assert root_tries(work).tolist() == expected[2]


def test_a_workspace_serves_a_second_call_from_a_clean_tree() -> None:
    rng = np.random.default_rng(3)
    T, absorbing = random_world(rng, 20)
    absorbing[:] = False
    H = rng.normal(size=(20, 4))
    priority = rng.random((20, 4))
    work = uct_workspace(200 * 40 + 1, 40)
    for root in (0, 7, 13):
        Q, expected_Q = np.zeros((20, 4)), np.zeros((20, 4))
        uct_planning(Q, H, T, absorbing, 0.9, root, 200, 2**62, 40, 2000.0, priority, work)
        reference_planning(expected_Q, H, T, absorbing, 0.9, root, 200, 2**62, 40, 2000.0, priority)
        assert Q.tobytes() == expected_Q.tobytes()
