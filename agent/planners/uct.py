"""aVI-TAMER: asynchronous value iteration along UCT-chosen trajectories (main paper).

A tabular Q, initialised to 0 and kept across steps; the agent acts greedily on Q at its
current state. During each step, planning runs depth-40 trajectories from the current state
chosen by UCT with a fresh tree, backing up each transition on the way back (see
``kernels.uct_planning``). The budget is a count of TD updates, so a replay is exact.

UCB constant: the paper says "the confidence value for UCT is 1" (default); the authors'
code effectively used 2·10/(1−γ) (2,000 at γ = 0.99), selectable as ``"code"``.
"""

from __future__ import annotations

from typing import Any, ClassVar, Literal

import numpy as np

from agent.features import FloatArray
from agent.gridworld import Task
from agent.planners.base import as_float_array
from agent.planners.kernels import uct_planning

UcbConstant = Literal["paper", "code"] | float


def ucb_constant_value(constant: UcbConstant, gamma: float) -> float:
    if constant == "paper":
        return 1.0
    if constant == "code":
        if gamma >= 1.0:
            raise ValueError(
                "the code's UCB constant 2·10/(1−γ) is infinite at γ = 1; give a number"
            )
        return 2.0 * 10.0 / (1.0 - gamma)
    if isinstance(constant, str) or constant < 0:
        raise ValueError("UCB constant must be 'paper', 'code' or a number >= 0")
    return float(constant)


class UctValueIteration:
    kind: ClassVar[str] = "avi"

    def __init__(
        self,
        task: Task,
        gamma: float,
        updates_per_step: int = 1000,
        depth: int = 40,
        ucb_constant: UcbConstant = "paper",
    ) -> None:
        if not 0.0 <= gamma <= 1.0:
            raise ValueError("γ must be in [0, 1]")
        if updates_per_step < 0 or depth < 1:
            raise ValueError("need updates per step >= 0 and depth >= 1")
        self.task = task
        self.gamma = float(gamma)
        self.updates_per_step = updates_per_step
        self.depth = depth
        self.ucb_constant = ucb_constant
        self.c = ucb_constant_value(ucb_constant, gamma)
        self.Q: FloatArray = np.zeros((task.n_states, task.env_next.shape[1]))

    def plan(self, H: FloatArray, state: int, priority: FloatArray) -> int:
        if self.updates_per_step == 0:
            return 0
        return int(
            uct_planning(
                self.Q,
                H,
                self.task.model_next,
                self.task.absorbing,
                self.gamma,
                state,
                self.updates_per_step,
                self.depth,
                self.c,
                priority,
            )
        )

    def action_values(self, H: FloatArray, state: int) -> FloatArray:
        del H
        result: FloatArray = self.Q[state].copy()
        return result

    def state_values(self, H: FloatArray) -> FloatArray:
        del H
        values: FloatArray = self.Q.max(axis=1)
        values[self.task.absorbing] = 0.0
        return values

    def to_dict(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "gamma": self.gamma,
            "updates_per_step": self.updates_per_step,
            "depth": self.depth,
            "ucb_constant": self.ucb_constant,
            "Q": self.Q.tolist(),
        }

    @classmethod
    def from_dict(cls, task: Task, data: dict[str, Any]) -> UctValueIteration:
        planner = cls(
            task, data["gamma"], data["updates_per_step"], data["depth"], data["ucb_constant"]
        )
        planner.Q = as_float_array(data["Q"])
        return planner


__all__ = ["UcbConstant", "UctValueIteration", "ucb_constant_value"]
