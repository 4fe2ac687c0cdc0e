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

from agent.gridworld import N_ACTIONS


@njit(cache=True, nogil=True)
def value_iteration_sweeps(V, H, T, absorbing, gamma, n_sweeps, order):  # type: ignore[no-untyped-def]
    """In-place (Gauss–Seidel) sweeps: V(s) = max_a H(s,a) + γ V(T(s,a)); V = 0 if absorbing.

    Each sweep visits the states in ``order``; within a sweep, later states already see this
    sweep's values (main paper, footnote 4), so the order matters until V has converged.
    """
    n_actions = H.shape[1]
    for _ in range(n_sweeps):
        for s in order:
            if absorbing[s]:
                V[s] = 0.0
                continue
            best = -np.inf
            for a in range(n_actions):
                q = H[s, a] + gamma * V[T[s, a]]
                if q > best:
                    best = q
            V[s] = best
    return n_sweeps * order.shape[0] * n_actions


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
def _uniform_pick(priority, s, node, visits):  # type: ignore[no-untyped-def]
    """One of the four moves, uniformly and afresh at each visit of a node, as the code's
    UCB picks when every bonus is infinite (γ = 1): a splitmix64 hash of the step's random
    priority of the state, the node and its visits, so a replay draws the same."""
    x = np.uint64(priority[s, 0] * 9007199254740992.0)  # the priority's 53 bits
    x ^= np.uint64(node) * np.uint64(0x9E3779B97F4A7C15)
    x ^= np.uint64(visits) << np.uint64(32)
    x ^= x >> np.uint64(30)
    x *= np.uint64(0xBF58476D1CE4E5B9)
    x ^= x >> np.uint64(27)
    x *= np.uint64(0x94D049BB133111EB)
    x ^= x >> np.uint64(31)
    return np.int64(x % np.uint64(N_ACTIONS))


@njit(cache=True, nogil=True, inline="always")
def _max_value(Q, s):  # type: ignore[no-untyped-def]
    """max_a Q(s, a) over the four moves, pairwise: a shorter dependency chain than a running
    maximum, and the same value (the maximum of floats without NaN does not depend on the
    order, but for the sign of a zero, which compares equal)."""
    return max(max(Q[s, 0], Q[s, 1]), max(Q[s, 2], Q[s, 3]))


# A tree node is a row of ``tree``: its state, its visits, how many of its actions have been
# tried, then per action its child and its tries. A child is a node (>= 0), none yet
# (NO_NODE), or an entry of the roll-out chains (``_chain_link``).
STATE, VISITS, TRIED, CHILD = 0, 1, 2, 3
NO_NODE = -1


@njit(cache=True, nogil=True, inline="always")
def _chain_link(entry):  # type: ignore[no-untyped-def]
    """The child link to chain entry ``entry``, and back (the map is its own inverse)."""
    return -2 - entry


@njit(cache=True, nogil=True)
def uct_planning(  # type: ignore[no-untyped-def]
    Q,
    H,
    T,
    absorbing,
    gamma,
    root,
    max_trajectories,
    max_updates,
    depth,
    c,
    priority,
    work,
    uniform_when_infinite=False,
):
    """aVI-TAMER's planning for one step: UCT-chosen trajectories from ``root``.

    A fresh tree (the previous step's is discarded, since Ĥ changed). At a node, untried
    actions come first, the best by Q (the greedy roll-out that extends a trajectory to full
    depth); once all are tried, UCB: Q(s,a) + c·sqrt(ln n(node) / n(node,a)). On the way back
    each transition gets Q(s,a) ← Ĥ(s,a) + γ max_a' Q(s',a'), 0 beyond an absorbing state
    (step size 1: transitions and the policy are deterministic). A trajectory ends at depth
    ``depth`` or at an absorbing state. Written for the grid's four moves (``N_ACTIONS``).

    Stops after ``max_trajectories`` trajectories or ``max_updates`` TD updates, whichever
    comes first (a trajectory is cut short to stay within ``max_updates``), and returns
    ``(updates, trajectories)``. With ``c`` = ∞ (γ = 1) UCB tries the least-tried action
    at a node, or, ``uniform_when_infinite``, picks uniformly at every visit, as the code's
    infinite bonuses did (``_uniform_pick``). ``work`` is a scratch ``uct_workspace`` whose
    capacity covers the budget; only the nodes this call creates are initialised, so a step
    costs what its trajectories cost, not what the workspace holds.

    **Roll-outs as chains.** Once a trajectory leaves the tree it creates a new node at every
    step, each visited once with one action tried. Nearly all of a step's nodes are such, and
    few of them are ever reached again. So a roll-out is kept as a chain of (state, action)
    entries, the last with no action (a node created, never visited), and an entry becomes a
    node (one visit, that action tried once, its child the next entry) only when a later
    trajectory reaches it: the same tree, and so the same choices, as making every node at
    once. (The roll-out's greedy choice is written out twice, not called: numba's inlining of
    a helper here made the kernel markedly slower.)
    """
    tree, chain_state, chain_action, log_count, path_s, path_a = work
    n_actions = N_ACTIONS
    edge = CHILD + n_actions  # the column of action 0's tries
    untried = np.empty(n_actions, dtype=np.bool_)
    every = np.ones(n_actions, dtype=np.bool_)
    no_tries = np.zeros(n_actions, dtype=np.int32)
    if absorbing[root] or max_trajectories <= 0 or max_updates <= 0:
        return 0, 0
    tree[0, STATE] = root
    tree[0, VISITS] = 0
    tree[0, TRIED] = 0
    for a in range(n_actions):
        tree[0, CHILD + a] = NO_NODE
        tree[0, edge + a] = 0
    n_nodes = 1
    n_entries = 0
    updates = 0
    trajectories = 0
    # Q is fixed during a descent, so each state's best action by Q (the roll-outs' choice)
    # is found once per trajectory: greedy_action[s], found in trajectory greedy_stamp[s]
    greedy_stamp = np.full(Q.shape[0], -1, dtype=np.int64)
    greedy_action = np.zeros(Q.shape[0], dtype=np.int64)
    while updates < max_updates and trajectories < max_trajectories:
        node = 0
        length = 0
        limit = min(depth, max_updates - updates)
        while length < limit:
            row = tree[node]
            s = row[STATE]
            if absorbing[s]:
                break
            tried = row[TRIED]
            tries = row[edge : edge + n_actions]
            if tried == 0:  # a node never visited (the root, or a chain's last entry)
                if greedy_stamp[s] == trajectories:
                    a = greedy_action[s]
                else:
                    a = _best_action(Q, s, priority, every, 0.0, no_tries, 0.0)
                    greedy_stamp[s] = trajectories
                    greedy_action[s] = a
            elif tried < n_actions:  # the best untried action by Q
                for b in range(n_actions):
                    untried[b] = tries[b] == 0
                a = _best_action(Q, s, priority, untried, 0.0, tries, 0.0)
            elif uniform_when_infinite and math.isinf(c):
                a = _uniform_pick(priority, s, node, row[VISITS])
            else:
                a = _best_action(Q, s, priority, every, log_count[row[VISITS]], tries, c)
            if tries[a] == 0:
                row[TRIED] = tried + 1
            row[VISITS] += 1
            tries[a] += 1
            path_s[length] = s
            path_a[length] = a
            length += 1
            child = row[CHILD + a]
            if child == NO_NODE:  # out of the tree: the roll-out, as a chain
                row[CHILD + a] = _chain_link(n_entries)
                s = T[s, a]
                while True:
                    chain_state[n_entries] = s
                    if length >= limit or absorbing[s]:
                        chain_action[n_entries] = NO_NODE
                        n_entries += 1
                        break
                    if greedy_stamp[s] == trajectories:
                        a = greedy_action[s]
                    else:
                        a = _best_action(Q, s, priority, every, 0.0, no_tries, 0.0)
                        greedy_stamp[s] = trajectories
                        greedy_action[s] = a
                    chain_action[n_entries] = a
                    n_entries += 1
                    path_s[length] = s
                    path_a[length] = a
                    length += 1
                    s = T[s, a]
                break
            if child < NO_NODE:  # a chain's entry, reached again: it becomes a node
                entry = _chain_link(child)
                child = n_nodes
                n_nodes += 1
                row[CHILD + a] = child
                made = tree[child]
                made[STATE] = chain_state[entry]
                for b in range(n_actions):
                    made[CHILD + b] = NO_NODE
                    made[edge + b] = 0
                b = chain_action[entry]
                if b == NO_NODE:
                    made[VISITS] = 0
                    made[TRIED] = 0
                else:
                    made[VISITS] = 1
                    made[TRIED] = 1
                    made[edge + b] = 1
                    made[CHILD + b] = _chain_link(entry + 1)
            node = child
        if length == 0:
            break
        # The backup, from the end. Each update's next state is the state updated just
        # before, at the action just updated: its new value is taken from the register, in
        # the same maximum as _max_value's, not read back from memory (this chain of dependent
        # updates is the planner's critical path).
        i = length - 1
        s, a = path_s[i], path_a[i]
        s2 = T[s, a]
        future = 0.0 if absorbing[s2] else _max_value(Q, s2)
        value = H[s, a] + gamma * future
        Q[s, a] = value
        for i in range(length - 2, -1, -1):
            s2, a2 = s, a  # = T[s, a], not absorbing: the trajectory went on from it
            s, a = path_s[i], path_a[i]
            q0 = value if a2 == 0 else Q[s2, 0]
            q1 = value if a2 == 1 else Q[s2, 1]
            q2 = value if a2 == 2 else Q[s2, 2]
            q3 = value if a2 == 3 else Q[s2, 3]
            value = H[s, a] + gamma * max(max(q0, q1), max(q2, q3))
            Q[s, a] = value
        updates += length
        trajectories += 1
    return updates, trajectories


@njit(cache=True, nogil=True)
def fill_log_table(log_count):  # type: ignore[no-untyped-def]
    """log_count[n] = ln n (n ≥ 1), with the same libm call UCB would make at each node."""
    log_count[0] = -np.inf
    for n in range(1, log_count.shape[0]):
        log_count[n] = math.log(float(n))


def uct_workspace(nodes: int, depth: int) -> tuple[np.ndarray, ...]:
    """Scratch arrays for ``uct_planning``: room for ``nodes`` tree nodes (one per TD update,
    plus the root) and paths of ``depth``. A chain entry, like a node, is made by a TD update,
    so the chains need no more room than the nodes."""
    log_count = np.empty(nodes + 1)
    fill_log_table(log_count)
    return (
        # a node's fields side by side, 32-bit: a step's tree stays in the cache
        np.empty((nodes, CHILD + 2 * N_ACTIONS), dtype=np.int32),  # tree
        np.empty(nodes, dtype=np.int32),  # chain_state
        np.empty(nodes, dtype=np.int32),  # chain_action
        log_count,
        np.empty(depth, dtype=np.int64),  # path_s
        np.empty(depth, dtype=np.int64),  # path_a
    )


def workspace_capacity(work: tuple[np.ndarray, ...]) -> tuple[int, int]:
    """The nodes and the path depth ``work`` has room for."""
    return work[0].shape[0], work[4].shape[0]


def root_tries(work: tuple[np.ndarray, ...]) -> np.ndarray:
    """How often each action was tried at the root in the last ``uct_planning`` on ``work``."""
    tries: np.ndarray = work[0][0, CHILD + N_ACTIONS : CHILD + 2 * N_ACTIONS].copy()
    return tries


def warm_up() -> None:
    """Compile (or load from numba's cache) every kernel, so no participant's first step
    waits for the compiler."""
    H = np.zeros((2, 4))
    T = np.zeros((2, 4), dtype=np.int64)
    absorbing = np.zeros(2, dtype=np.bool_)
    value_iteration_sweeps(np.zeros(2), H, T, absorbing, 0.9, 1, np.arange(2))
    relative_value_iteration_sweeps(np.zeros(2), H, T, absorbing, 0, 0.5, 1)
    work = uct_workspace(5, 2)
    uct_planning(np.zeros((2, 4)), H, T, absorbing, 0.9, 0, 2, 4, 2, 1.0, np.zeros((2, 4)), work)


@njit(cache=True, nogil=True)
def value_iteration_walks(  # type: ignore[no-untyped-def]
    V, H, T, absorbing, gamma, n_sweeps, order, env_next, terminal, start, goal, starts, limit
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
            value_iteration_sweeps(V, H, T, absorbing, gamma, n_sweeps, order)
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
