"""What every planner offers the learner: plan during a step, score actions, expose values."""

from __future__ import annotations

from typing import Any, ClassVar, Protocol

import numpy as np

from agent.features import FloatArray


class Planner(Protocol):
    kind: ClassVar[str]
    heavy: ClassVar[bool]
    """A step's planning takes long enough (milliseconds) to be worth another thread."""

    def plan(self, H: FloatArray, state: int, priority: FloatArray, seconds: float = ...) -> int:
        """One step's worth of planning from ``state`` for a step on screen ``seconds`` of
        the schedule; returns the TD updates performed."""
        ...

    def action_values(self, H: FloatArray, state: int) -> FloatArray:
        """The values the greedy action maximises at ``state``."""
        ...

    def state_values(self, H: FloatArray) -> FloatArray:
        """V(s) for every state (for heat maps and analysis)."""
        ...

    def planning_state(self) -> bytes:
        """Everything of the planner that its next ``plan`` and ``action_values`` read, as
        bytes: from the same position, with the same Ĥ and priorities, a planner whose state
        repeats makes the same moves again."""
        ...

    def to_dict(self) -> dict[str, Any]: ...


def as_float_array(values: list[float]) -> FloatArray:
    return np.asarray(values, dtype=np.float64)
