"""aVI-TAMER: asynchronous value iteration along UCT-chosen trajectories (main paper).

A tabular Q, initialised to 0 and kept across steps; the agent acts greedily on Q at its
current state. During each step, planning runs depth-40 trajectories from the current state
chosen by UCT with a fresh tree, backing up each transition on the way back (see
``kernels.uct_planning``).

**Budget.** A count of planning trajectories per step, as the authors' code counted its
planning samples (``AsynchDPAgent.numMCSamples``, one per ``createTreePathSample``); a count,
not a time, so a replay is exact. Runs stored before the budget was counted in trajectories
give a count of TD updates instead (``updates_per_step``): it is read as what it was and
replayed with the same cut-off (the last trajectory of a step cut short at the budget).

**UCB constant.** The authors' code overrides the paper's "the confidence value for UCT is
1" with 2·10/(1−γ) (2,000 at γ = 0.99; ``"code"``, the default, since the published results
came from that code); the paper's 1 is ``"paper"``. At γ = 1 the code's formula divides by
zero: Java's doubles make every bonus infinite, and its UCB then picks uniformly among the
actions at every visit of a node (``"uniform"``, the default); or we take the limit
c → ∞, in which UCB tries the least-tried action at a node (ties by Q, then by the step's
random priority: ``"least-tried"``). The study never ran aVI-TAMER at γ = 1.
"""

from __future__ import annotations

import math
import threading
from typing import Any, ClassVar, Literal, get_args

import numpy as np

from agent.features import FloatArray
from agent.gridworld import N_ACTIONS, Task
from agent.planners.base import as_float_array
from agent.planners.kernels import uct_planning, uct_workspace, workspace_capacity
from agent.timing import STEP_S

UcbConstant = Literal["paper", "code"] | float
UcbAtGammaOne = Literal["uniform", "least-tried"]
UCB_AT_GAMMA_ONE: tuple[str, ...] = get_args(UcbAtGammaOne)


def ucb_constant_value(constant: UcbConstant, gamma: float) -> float:
    """The constant c of UCB's bonus c·sqrt(ln n(s) / n(s,a)); ∞ for ``code`` at γ = 1."""
    if constant == "paper":
        return 1.0
    if constant == "code":
        if gamma >= 1.0:
            return math.inf
        return 2.0 * 10.0 / (1.0 - gamma)
    if isinstance(constant, str) or not constant >= 0:
        raise ValueError("UCB constant must be 'paper', 'code' or a number >= 0")
    return float(constant)


_scratch = threading.local()


def scratch_workspace(nodes: int, depth: int) -> tuple[np.ndarray, ...]:
    """This thread's scratch space for a step's tree, grown to the largest asked for.

    The tree is rebuilt at every step, so nothing in it outlives a call: one workspace per
    thread serves every planner that thread runs, and stays in that core's cache instead of
    one per participant falling out of it."""
    work: tuple[np.ndarray, ...] | None = getattr(_scratch, "work", None)
    held_nodes, held_depth = (0, 0) if work is None else workspace_capacity(work)
    if work is None or held_nodes < nodes or held_depth < depth:
        work = uct_workspace(max(nodes, held_nodes), max(depth, held_depth))
        _scratch.work = work
    return work


class UctValueIteration:
    kind: ClassVar[str] = "avi"
    heavy: ClassVar[bool] = True

    def __init__(
        self,
        task: Task,
        gamma: float,
        trajectories_per_step: int | None,
        depth: int,
        ucb_constant: UcbConstant,
        *,
        at_gamma_one: UcbAtGammaOne,
        updates_per_step: int | None = None,
    ) -> None:
        """No defaults (a learner's come from ``LearnerConfig``). Give the budget as
        ``trajectories_per_step`` or, for a run stored with the earlier budget, as
        ``updates_per_step`` (then ``trajectories_per_step`` must be ``None``)."""
        if not 0.0 <= gamma <= 1.0:
            raise ValueError("γ must be in [0, 1]")
        if (trajectories_per_step is None) == (updates_per_step is None):
            raise ValueError("give the budget once: in trajectories, or in TD updates")
        budget = trajectories_per_step if updates_per_step is None else updates_per_step
        if budget is None or budget < 0 or depth < 1:
            raise ValueError("need a budget >= 0 and depth >= 1")
        if task.env_next.shape[1] != N_ACTIONS:
            raise ValueError(f"aVI-TAMER plans over the grid's {N_ACTIONS} moves")
        self.task = task
        self.gamma = float(gamma)
        self.trajectories_per_step = trajectories_per_step
        self.updates_per_step = updates_per_step
        self.depth = depth
        self.ucb_constant = ucb_constant
        self.c = ucb_constant_value(ucb_constant, gamma)
        if at_gamma_one not in UCB_AT_GAMMA_ONE:
            raise ValueError(f"unknown UCB rule at γ = 1 {at_gamma_one!r}")
        self.at_gamma_one = at_gamma_one
        self.Q: FloatArray = np.zeros((task.n_states, task.env_next.shape[1]))
        most_updates = budget if updates_per_step is not None else budget * depth
        self._nodes = most_updates + 1  # a step's tree has a node per TD update at most
        self.last_trajectories = 0

    def plan(self, H: FloatArray, state: int, priority: FloatArray, seconds: float = STEP_S) -> int:
        del seconds  # a count of trajectories a step, however long it is on screen
        if self.trajectories_per_step is not None:
            most_trajectories, most_updates = self.trajectories_per_step, np.iinfo(np.int64).max
        else:
            assert self.updates_per_step is not None
            most_trajectories, most_updates = np.iinfo(np.int64).max, self.updates_per_step
        updates, trajectories = uct_planning(
            self.Q,
            H,
            self.task.model_next,
            self.task.absorbing,
            self.gamma,
            state,
            most_trajectories,
            most_updates,
            self.depth,
            self.c,
            priority,
            scratch_workspace(self._nodes, self.depth),
            self.at_gamma_one == "uniform",
        )
        self.last_trajectories = int(trajectories)
        return int(updates)

    def action_values(self, H: FloatArray, state: int) -> FloatArray:
        del H
        result: FloatArray = self.Q[state].copy()
        return result

    def state_values(self, H: FloatArray) -> FloatArray:
        del H
        values: FloatArray = self.Q.max(axis=1)
        values[self.task.absorbing] = 0.0
        return values

    def planning_state(self) -> bytes:
        return self.Q.tobytes()

    def to_dict(self) -> dict[str, Any]:
        budget: dict[str, int] = (
            {"updates_per_step": self.updates_per_step}
            if self.updates_per_step is not None
            else {"trajectories_per_step": self.trajectories_per_step or 0}
        )
        return {
            "kind": self.kind,
            "gamma": self.gamma,
            **budget,
            "depth": self.depth,
            "ucb_constant": self.ucb_constant,
            "at_gamma_one": self.at_gamma_one,
            "Q": self.Q.tolist(),
        }

    @classmethod
    def from_dict(cls, task: Task, data: dict[str, Any]) -> UctValueIteration:
        planner = cls(
            task,
            data["gamma"],
            data["trajectories_per_step"],
            data["depth"],
            data["ucb_constant"],
            updates_per_step=data["updates_per_step"],
            at_gamma_one=data["at_gamma_one"],
        )
        planner.Q = as_float_array(data["Q"])
        return planner


__all__ = [
    "UCB_AT_GAMMA_ONE",
    "UcbAtGammaOne",
    "UcbConstant",
    "UctValueIteration",
    "ucb_constant_value",
]
