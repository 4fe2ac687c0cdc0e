"""Compiled inner loops of the planners (numba, ``nopython``).

These are the only hot loops of a live session: VI-TAMER's default is 4,800 state–action
backups per 800 ms step, aVI-TAMER's 1,000 depth-40 trajectories (up to 40,000 tree-guided TD
updates). They release the GIL (``nogil``), so a server can plan on every core. Each kernel is a
plain function of arrays so it stays readable next to the maths it implements, and it draws
no random numbers itself: tie-breaking priorities come from the learner's seeded generator.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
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


@njit(cache=True, nogil=True)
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


@njit(cache=True, nogil=True)
def _best_action(Q, s, priority, candidates_mask, bonus_numerator, counts, c):  # type: ignore[no-untyped-def]
    """argmax over candidate actions of Q(s,a) (+ UCB bonus when ``c`` > 0); ties by priority.

    ``c`` = ∞ is the limit of UCB as the constant grows: the least-tried action, ties by Q,
    then by priority (the code's 2·10/(1−γ) at γ = 1).
    """
    best_a = -1
    if math.isinf(c):
        fewest = np.inf
        best_q = -np.inf
        best_p = -1.0
        for a in range(Q.shape[1]):
            if not candidates_mask[a]:
                continue
            n = counts[a]
            q = Q[s, a]
            p = priority[s, a]
            if n < fewest or (n == fewest and (q > best_q or (q == best_q and p > best_p))):
                best_a, fewest, best_q, best_p = a, n, q, p
        return best_a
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


@njit(cache=True, nogil=True, inline="always")
def _max_value(Q, s):  # type: ignore[no-untyped-def]
    """max_a Q(s, a), pairwise for four actions: a shorter dependency chain than a running
    maximum, and the same value (the maximum of floats without NaN does not depend on the
    order, but for the sign of a zero, which compares equal)."""
    if Q.shape[1] == 4:
        return max(max(Q[s, 0], Q[s, 1]), max(Q[s, 2], Q[s, 3]))
    best = Q[s, 0]
    for a in range(1, Q.shape[1]):
        best = max(best, Q[s, a])
    return best


@njit(cache=True, nogil=True)
def uct_planning(  # type: ignore[no-untyped-def]
    Q, H, T, absorbing, gamma, root, max_trajectories, max_updates, depth, c, priority, work
):
    """aVI-TAMER's planning for one step: UCT-chosen trajectories from ``root``.

    A fresh tree (the previous step's is discarded, since Ĥ changed). At a node, untried
    actions come first, the best by Q (the greedy roll-out that extends a trajectory to full
    depth); once all are tried, UCB: Q(s,a) + c·sqrt(ln n(node) / n(node,a)). On the way back
    each transition gets Q(s,a) ← Ĥ(s,a) + γ max_a' Q(s',a'), 0 beyond an absorbing state
    (step size 1: transitions and the policy are deterministic). A trajectory ends at depth
    ``depth`` or at an absorbing state.

    Stops after ``max_trajectories`` trajectories or ``max_updates`` TD updates, whichever
    comes first (a trajectory is cut short to stay within ``max_updates``), and returns
    ``(updates, trajectories)``. ``work`` is a scratch ``uct_workspace`` whose capacity covers
    the budget; the tree lives in it and only the nodes this call creates are initialised, so
    a step costs what its trajectories cost, not what the workspace holds.
    """
    node_state, child, n_node, n_edge, n_tried, log_count, path_s, path_a = work
    n_actions = H.shape[1]
    untried = np.empty(n_actions, dtype=np.bool_)
    all_true = np.ones(n_actions, dtype=np.bool_)
    if absorbing[root] or max_trajectories <= 0 or max_updates <= 0:
        return 0, 0
    node_state[0] = root
    n_node[0] = 0
    n_tried[0] = 0
    for a in range(n_actions):
        child[0, a] = -1
        n_edge[0, a] = 0
    n_nodes = 1
    updates = 0
    trajectories = 0
    greedy_stamp = np.full(Q.shape[0], -1, dtype=np.int64)
    greedy_action = np.zeros(Q.shape[0], dtype=np.int64)
    while updates < max_updates and trajectories < max_trajectories:
        node = 0
        length = 0
        limit = min(depth, max_updates - updates)
        while length < limit:
            s = node_state[node]
            if absorbing[s]:
                break
            if n_tried[node] == 0:  # a new node (the roll-out): the best action by Q
                # Q is fixed during a descent, so each state's best action is found once
                if greedy_stamp[s] == trajectories:
                    a = greedy_action[s]
                else:
                    a = _best_action(Q, s, priority, all_true, 0.0, n_edge[node], 0.0)
                    greedy_stamp[s] = trajectories
                    greedy_action[s] = a
            elif n_tried[node] < n_actions:  # the best untried action by Q
                for b in range(n_actions):
                    untried[b] = n_edge[node, b] == 0
                a = _best_action(Q, s, priority, untried, 0.0, n_edge[node], 0.0)
            else:
                bonus_numerator = log_count[n_node[node]]
                a = _best_action(Q, s, priority, all_true, bonus_numerator, n_edge[node], c)
            next_node = child[node, a]
            if next_node == -1:
                next_node = n_nodes
                child[node, a] = next_node
                node_state[next_node] = T[s, a]
                n_node[next_node] = 0
                n_tried[next_node] = 0
                for b in range(n_actions):
                    child[next_node, b] = -1
                    n_edge[next_node, b] = 0
                n_nodes += 1
            if n_edge[node, a] == 0:
                n_tried[node] += 1
            n_node[node] += 1
            n_edge[node, a] += 1
            path_s[length] = s
            path_a[length] = a
            length += 1
            node = next_node
        for i in range(length - 1, -1, -1):
            s = path_s[i]
            a = path_a[i]
            s2 = T[s, a]
            future = 0.0
            if not absorbing[s2]:
                future = _max_value(Q, s2)
            Q[s, a] = H[s, a] + gamma * future
            updates += 1
        if length == 0:
            break
        trajectories += 1
    return updates, trajectories


@njit(cache=True, nogil=True)
def fill_log_table(log_count):  # type: ignore[no-untyped-def]
    """log_count[n] = ln n (n ≥ 1), with the same libm call UCB would make at each node."""
    log_count[0] = -np.inf
    for n in range(1, log_count.shape[0]):
        log_count[n] = math.log(float(n))


def uct_workspace(nodes: int, depth: int, n_actions: int) -> tuple[np.ndarray, ...]:
    """Scratch arrays for ``uct_planning``: room for ``nodes`` tree nodes, paths of ``depth``."""
    log_count = np.empty(nodes + 1)
    fill_log_table(log_count)
    # 32-bit counts and links keep a step's tree (up to 40,000 nodes) in the cache
    return (
        np.empty(nodes, dtype=np.int32),  # node_state
        np.empty((nodes, n_actions), dtype=np.int32),  # child
        np.empty(nodes, dtype=np.int32),  # n_node: visits of the node
        np.empty((nodes, n_actions), dtype=np.int32),  # n_edge: tries of each action there
        np.empty(nodes, dtype=np.int32),  # n_tried: actions tried at least once
        log_count,
        np.empty(depth, dtype=np.int64),  # path_s
        np.empty(depth, dtype=np.int64),  # path_a
    )


def warm_up() -> None:
    """Compile (or load from numba's cache) every kernel, so no participant's first step
    waits for the compiler."""
    H = np.zeros((2, 4))
    T = np.zeros((2, 4), dtype=np.int64)
    absorbing = np.zeros(2, dtype=np.bool_)
    value_iteration_sweeps(np.zeros(2), H, T, absorbing, 0.9, 1)
    relative_value_iteration_sweeps(np.zeros(2), H, T, absorbing, 0, 0.5, 1)
    work = uct_workspace(5, 2, 4)
    uct_planning(np.zeros((2, 4)), H, T, absorbing, 0.9, 0, 2, 4, 2, 1.0, np.zeros((2, 4)), work)


@njit(cache=True, nogil=True)
def value_iteration_walks(  # type: ignore[no-untyped-def]
    V, H, T, absorbing, gamma, n_sweeps, env_next, terminal, start, goal, starts, limit
):
    """Post-training walks of a value-iteration agent from several starts: at each step every
    walker takes the greedy action on V (the first of equal values), then V gets one step's
    sweeps, as ``agent.posttraining.walk_to_goal`` plans after each move. Value iteration's
    sweeps cover every state whatever the agent's position, so the walkers share V. Returns,
    per start, the step on which the water was reached, or −1 if not before ``limit``.
    ``V`` is changed in place."""
    n_actions = H.shape[1]
    state = starts.copy()
    result = np.full(len(starts), -1)
    walking = len(starts)
    before = np.empty_like(V)
    settled = False
    for step in range(1, limit):
        for i in range(len(starts)):
            if result[i] >= 0:
                continue
            s = state[i]
            best = -np.inf
            action = 0
            for a in range(n_actions):
                q = H[s, a] + gamma * V[T[s, a]]
                if q > best:
                    best = q
                    action = a
            landed = env_next[s, action]
            if landed == goal:
                result[i] = step
                walking -= 1
            elif terminal[landed]:
                state[i] = start
            else:
                state[i] = landed
        if walking == 0:
            break
        if not settled:
            before[:] = V
            value_iteration_sweeps(V, H, T, absorbing, gamma, n_sweeps)
            # sweeps that changed nothing change nothing again: V is the same from here on
            settled = np.array_equal(before, V)
    return result


@njit(cache=True, nogil=True)
def max_plus_closure(best, reach):  # type: ignore[no-untyped-def]
    """Floyd–Warshall in the (max, +) semiring and of reachability, in place: after step k,
    ``best[i, j]`` = max(best[i, j], best[i, k] + best[k, j]) with row and column k taken
    from before the step (exactly ``numpy.maximum`` of the whole matrix at once)."""
    n = best.shape[0]
    row = np.empty(n)
    column = np.empty(n)
    for k in range(n):
        for i in range(n):
            row[i] = best[k, i]
            column[i] = best[i, k]
        for i in range(n):
            for j in range(n):
                candidate = column[i] + row[j]
                if candidate > best[i, j]:
                    best[i, j] = candidate
        for i in range(n):
            if reach[i, k]:
                for j in range(n):
                    if reach[k, j]:
                        reach[i, j] = True
