"""VI-TAMER: value iteration on the MDP {S, A, T, Ĥ, γ} (main paper, "VI-TAMER").

V starts at 0 once, at the start of training, and is never reset. During each step it runs
in-place sweeps on the Ĥ of that step's decision: one every ``sweep_interval_s`` of the
step's scheduled time, as the released code's sweep timer did (40 in an 800 ms step, 4,640
backups on Loop-Maze, 130 over an episode's end), or a fixed ``sweeps_per_step`` (the
papers' 40). The order of the states within a sweep is the code's (``columns``: x outer, y
inner, the water and the pit left out) or row by row over every state (``rows``). γ = 0 is
plain TAMER: the greedy action then maximises Ĥ alone.
"""

from __future__ import annotations

from typing import Any, ClassVar, Literal, get_args

import numpy as np

from agent.features import FloatArray
from agent.gridworld import IntArray, Task
from agent.planners.base import as_float_array
from agent.planners.kernels import value_iteration_sweeps
from agent.timing import STEP_S

SweepOrder = Literal["columns", "rows"]
SWEEP_ORDERS: tuple[str, ...] = get_args(SweepOrder)


def sweep_order(task: Task, order: SweepOrder) -> IntArray:
    """The states in the order a sweep visits them."""
    if order == "rows":
        return np.arange(task.n_states, dtype=np.int64)
    if order == "columns":
        swept = [s for s in range(task.n_states) if not task.terminal[s]]
        return np.array(sorted(swept, key=lambda s: task.cells[s]), dtype=np.int64)
    raise ValueError(f"unknown sweep order {order!r}; use 'columns' or 'rows'")


class ValueIteration:
    kind: ClassVar[str] = "vi"
    heavy: ClassVar[bool] = False

    def __init__(
        self,
        task: Task,
        gamma: float,
        sweeps_per_step: int,
        *,
        sweep_interval_s: float | None,
        order: SweepOrder,
    ) -> None:
        """No defaults: a learner's come from ``LearnerConfig`` (``agent.planners.registry``)."""
        if not 0.0 <= gamma <= 1.0:
            raise ValueError("γ must be in [0, 1]")
        if sweeps_per_step < 0:
            raise ValueError("sweeps per step must be >= 0")
        if sweep_interval_s is not None and not sweep_interval_s > 0:
            raise ValueError("the sweep interval must be positive")
        self.task = task
        self.gamma = float(gamma)
        self.sweeps_per_step = sweeps_per_step
        self.sweep_interval_s = sweep_interval_s
        self.order_name: SweepOrder = order
        self.order = sweep_order(task, order)
        self.V: FloatArray = np.zeros(task.n_states)

    def sweeps_during(self, seconds: float) -> int:
        """The sweeps of a step on screen for ``seconds`` of the schedule."""
        if self.sweep_interval_s is None:
            return self.sweeps_per_step
        return round(seconds / self.sweep_interval_s)

    def plan(self, H: FloatArray, state: int, priority: FloatArray, seconds: float = STEP_S) -> int:
        del state, priority  # full sweeps need neither a root nor tie-breaking
        return int(
            value_iteration_sweeps(
                self.V,
                H,
                self.task.model_next,
                self.task.absorbing,
                self.gamma,
                self.sweeps_during(seconds),
                self.order,
            )
        )

    def action_values(self, H: FloatArray, state: int) -> FloatArray:
        result: FloatArray = H[state] + self.gamma * self.V[self.task.model_next[state]]
        return result

    def state_values(self, H: FloatArray) -> FloatArray:
        del H
        return self.V.copy()

    def planning_state(self) -> bytes:
        return self.V.tobytes()

    def to_dict(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "gamma": self.gamma,
            "sweeps_per_step": self.sweeps_per_step,
            "sweep_interval_s": self.sweep_interval_s,
            "order": self.order_name,
            "V": self.V.tolist(),
        }

    @classmethod
    def from_dict(cls, task: Task, data: dict[str, Any]) -> ValueIteration:
        planner = cls(
            task,
            data["gamma"],
            data["sweeps_per_step"],
            sweep_interval_s=data["sweep_interval_s"],
            order=data["order"],
        )
        planner.V = as_float_array(data["V"])
        return planner
