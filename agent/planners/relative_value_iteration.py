"""RVI-TAMER (new): relative value iteration on Ĥ for the average-reward objective (seed 004).

For a continuing task γ = 1 is the natural objective, but plain value iteration then grows
without bound. Relative value iteration (White) subtracts the value of a reference state (the
start) after each sweep, so V stays finite and converges to the bias (relative values) h;
the subtracted amount estimates the gain ρ, the average reward per step. The greedy policy
maximises Ĥ(s,a) + h(T(s,a)). An aperiodicity transform (step size τ, default 0.5) makes
the iteration converge on periodic chains, which deterministic grid policies usually are;
it does not change the fixed point h. Same sweep budget as VI-TAMER.

Designed for continuing tasks; in the episodic variant terminal states keep value 0.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from agent.features import FloatArray
from agent.gridworld import Task
from agent.planners.base import as_float_array
from agent.planners.kernels import relative_value_iteration_sweeps
from agent.timing import STEP_S


class RelativeValueIteration:
    kind: ClassVar[str] = "rvi"
    heavy: ClassVar[bool] = False

    def __init__(self, task: Task, sweeps_per_step: int, step_size: float) -> None:
        """No defaults: a learner's come from ``LearnerConfig`` (``agent.planners.registry``)."""
        if not 0.0 < step_size <= 1.0:
            raise ValueError("the aperiodicity step size must be in (0, 1]")
        self.task = task
        self.sweeps_per_step = sweeps_per_step
        self.step_size = float(step_size)
        self.V: FloatArray = np.zeros(task.n_states)
        self.gain = 0.0

    def plan(self, H: FloatArray, state: int, priority: FloatArray, seconds: float = STEP_S) -> int:
        del state, priority, seconds  # a count of sweeps a step, from no root
        if self.sweeps_per_step:
            self.gain = float(
                relative_value_iteration_sweeps(
                    self.V,
                    H,
                    self.task.model_next,
                    self.task.absorbing,
                    self.task.start,
                    self.step_size,
                    self.sweeps_per_step,
                )
            )
        return int(self.sweeps_per_step * H.shape[0] * H.shape[1])

    def action_values(self, H: FloatArray, state: int) -> FloatArray:
        result: FloatArray = H[state] + self.V[self.task.model_next[state]]
        return result

    def state_values(self, H: FloatArray) -> FloatArray:
        del H
        return self.V.copy()

    def planning_state(self) -> bytes:
        return self.V.tobytes()  # the gain is written by a plan, never read

    def to_dict(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "sweeps_per_step": self.sweeps_per_step,
            "step_size": self.step_size,
            "V": self.V.tolist(),
            "gain": self.gain,
        }

    @classmethod
    def from_dict(cls, task: Task, data: dict[str, Any]) -> RelativeValueIteration:
        planner = cls(task, data["sweeps_per_step"], data["step_size"])
        planner.V = as_float_array(data["V"])
        planner.gain = float(data["gain"])
        return planner
