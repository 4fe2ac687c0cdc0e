"""Compiled inner loops of the planners (numba, ``nopython``).

These are the only hot loops of a live session: VI-TAMER's default is 4,800 state–action
backups per 800 ms step, aVI-TAMER's 1,000–4,800 tree-guided TD updates. Each kernel is a
plain function of arrays so it stays readable next to the maths it implements, and it draws
no random numbers itself: tie-breaking priorities come from the learner's seeded generator.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def value_iteration_sweeps(V, H, T, absorbing, gamma, n_sweeps):  # type: ignore[no-untyped-def]
    """In-place (Gauss–Seidel) sweeps: V(s) = max_a H(s,a) + γ V(T(s,a)); V = 0 if absorbing.

    Within a sweep, later states already see this sweep's values (main paper, footnote 4).
    """
    n_states, n_actions = H.shape
    for _ in range(n_sweeps):
        for s in range(n_states):
            if absorbing[s]:
                V[s] = 0.0
                continue
            best = -np.inf
            for a in range(n_actions):
                q = H[s, a] + gamma * V[T[s, a]]
                if q > best:
                    best = q
            V[s] = best
    return n_sweeps * n_states * n_actions


@njit(cache=True)
def relative_value_iteration_sweeps(V, H, T, absorbing, reference, step_size, n_sweeps):  # type: ignore[no-untyped-def]
    """Relative value iteration (White; seed 004), synchronous sweeps, no discounting.

    Each sweep computes TV(s) = max_a H(s,a) + V(T(s,a)) from the previous sweep's values
    (synchronous, unlike VI-TAMER's in-place sweeps: an in-place sweep mixes values of two
    iterations, which shifts the relative fixed point), applies the aperiodicity transform
    V ← (1−τ)V + τ TV, then subtracts V(reference) from every state so values stay finite.
    Returns the gain (average reward per step) estimated at the reference state.
    """
    n_states, n_actions = H.shape
    backup = np.empty(n_states)
    gain = 0.0
    for _ in range(n_sweeps):
        for s in range(n_states):
            if absorbing[s]:
                backup[s] = 0.0
                continue
            best = -np.inf
            for a in range(n_actions):
                q = H[s, a] + V[T[s, a]]
                if q > best:
                    best = q
            backup[s] = best
        gain = backup[reference] - V[reference]
        offset = (1.0 - step_size) * V[reference] + step_size * backup[reference]
        for s in range(n_states):
            if absorbing[s]:
                V[s] = 0.0
            else:
                V[s] = (1.0 - step_size) * V[s] + step_size * backup[s] - offset
    return gain


@njit(cache=True)
def _best_action(Q, s, priority, candidates_mask, bonus_numerator, counts, c):  # type: ignore[no-untyped-def]
    """argmax over candidate actions of Q(s,a) (+ UCB bonus when ``c`` > 0); ties by priority."""
    best_a = -1
    best_v = -np.inf
    best_p = -1.0
    for a in range(Q.shape[1]):
        if not candidates_mask[a]:
            continue
        v = Q[s, a]
        if c > 0.0:
            v += c * math.sqrt(bonus_numerator / counts[a])
        p = priority[s, a]
        if v > best_v or (v == best_v and p > best_p):
            best_a, best_v, best_p = a, v, p
    return best_a


@njit(cache=True)
def uct_planning(Q, H, T, absorbing, gamma, root, budget, depth, c, priority):  # type: ignore[no-untyped-def]
    """aVI-TAMER's planning for one step: UCT-chosen trajectories from ``root``.

    A fresh tree (the previous step's is discarded, since Ĥ changed). At a node, untried
    actions come first, the best by Q (the greedy roll-out that extends a trajectory to full
    depth); once all are tried, UCB: Q(s,a) + c·sqrt(ln n(node) / n(node,a)). On the way back
    each transition gets Q(s,a) ← Ĥ(s,a) + γ max_a' Q(s',a'), 0 beyond an absorbing state
    (step size 1: transitions and the policy are deterministic). Stops after exactly
    ``budget`` TD updates (the last trajectory is cut short if needed) and returns the count.
    """
    n_actions = H.shape[1]
    max_nodes = budget + 1
    node_state = np.empty(max_nodes, dtype=np.int64)
    child = np.full((max_nodes, n_actions), -1, dtype=np.int64)
    n_node = np.zeros(max_nodes, dtype=np.float64)
    n_edge = np.zeros((max_nodes, n_actions), dtype=np.float64)
    untried = np.empty(n_actions, dtype=np.bool_)
    all_true = np.ones(n_actions, dtype=np.bool_)
    path_s = np.empty(depth, dtype=np.int64)
    path_a = np.empty(depth, dtype=np.int64)
    node_state[0] = root
    n_nodes = 1
    updates = 0
    if absorbing[root]:
        return 0
    while updates < budget:
        node = 0
        length = 0
        limit = min(depth, budget - updates)
        while length < limit:
            s = node_state[node]
            if absorbing[s]:
                break
            any_untried = False
            for a in range(n_actions):
                untried[a] = n_edge[node, a] == 0.0
                any_untried = any_untried or untried[a]
            if any_untried:
                a = _best_action(Q, s, priority, untried, 0.0, n_edge[node], 0.0)
            else:
                a = _best_action(Q, s, priority, all_true, math.log(n_node[node]), n_edge[node], c)
            if child[node, a] == -1:
                child[node, a] = n_nodes
                node_state[n_nodes] = T[s, a]
                n_nodes += 1
            n_node[node] += 1.0
            n_edge[node, a] += 1.0
            path_s[length] = s
            path_a[length] = a
            length += 1
            node = child[node, a]
        for i in range(length - 1, -1, -1):
            s = path_s[i]
            a = path_a[i]
            s2 = T[s, a]
            future = 0.0
            if not absorbing[s2]:
                future = Q[s2, 0]
                for a2 in range(1, n_actions):
                    if Q[s2, a2] > future:
                        future = Q[s2, a2]
            Q[s, a] = H[s, a] + gamma * future
            updates += 1
        if length == 0:
            break
    return updates


def warm_up() -> None:
    """Compile (or load from numba's cache) every kernel, so no participant's first step
    waits for the compiler."""
    H = np.zeros((2, 4))
    T = np.zeros((2, 4), dtype=np.int64)
    absorbing = np.zeros(2, dtype=np.bool_)
    value_iteration_sweeps(np.zeros(2), H, T, absorbing, 0.9, 1)
    relative_value_iteration_sweeps(np.zeros(2), H, T, absorbing, 0, 0.5, 1)
    uct_planning(np.zeros((2, 4)), H, T, absorbing, 0.9, 0, 4, 2, 1.0, np.zeros((2, 4)))
