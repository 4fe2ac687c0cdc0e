"""VI-TAMER: value iteration on the MDP {S, A, T, Ĥ, γ} (main paper, "VI-TAMER").

V starts at 0 once, at the start of training, and is never reset; each step runs a fixed
number of in-place sweeps (default 40: one per 20 ms of an 800 ms step, 4,800 backups on
Loop-Maze). γ = 0 is plain TAMER: the greedy action then maximises Ĥ alone.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from agent.features import FloatArray
from agent.gridworld import Task
from agent.planners.base import as_float_array
from agent.planners.kernels import value_iteration_sweeps


class ValueIteration:
    kind: ClassVar[str] = "vi"
    heavy: ClassVar[bool] = False

    def __init__(self, task: Task, gamma: float, sweeps_per_step: int = 40) -> None:
        if not 0.0 <= gamma <= 1.0:
            raise ValueError("γ must be in [0, 1]")
        if sweeps_per_step < 0:
            raise ValueError("sweeps per step must be >= 0")
        self.task = task
        self.gamma = float(gamma)
        self.sweeps_per_step = sweeps_per_step
        self.V: FloatArray = np.zeros(task.n_states)

    def plan(self, H: FloatArray, state: int, priority: FloatArray) -> int:
        del state, priority  # full sweeps need neither a root nor tie-breaking
        return int(
            value_iteration_sweeps(
                self.V,
                H,
                self.task.model_next,
                self.task.absorbing,
                self.gamma,
                self.sweeps_per_step,
            )
        )

    def action_values(self, H: FloatArray, state: int) -> FloatArray:
        result: FloatArray = H[state] + self.gamma * self.V[self.task.model_next[state]]
        return result

    def state_values(self, H: FloatArray) -> FloatArray:
        del H
        return self.V.copy()

    def to_dict(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "gamma": self.gamma,
            "sweeps_per_step": self.sweeps_per_step,
            "V": self.V.tolist(),
        }

    @classmethod
    def from_dict(cls, task: Task, data: dict[str, Any]) -> ValueIteration:
        planner = cls(task, data["gamma"], data["sweeps_per_step"])
        planner.V = as_float_array(data["V"])
        return planner
