"""What every planner offers the learner: plan during a step, score actions, expose values."""

from __future__ import annotations

from typing import Any, ClassVar, Protocol

import numpy as np

from agent.features import FloatArray
from agent.gridworld import Task


class Planner(Protocol):
    kind: ClassVar[str]
    heavy: ClassVar[bool]
    """A step's planning takes long enough (milliseconds) to be worth another thread."""

    def plan(self, H: FloatArray, state: int, priority: FloatArray) -> int:
        """One step's worth of planning from ``state``; returns the TD updates performed."""
        ...

    def action_values(self, H: FloatArray, state: int) -> FloatArray:
        """The values the greedy action maximises at ``state``."""
        ...

    def state_values(self, H: FloatArray) -> FloatArray:
        """V(s) for every state (for heat maps and analysis)."""
        ...

    def to_dict(self) -> dict[str, Any]: ...


def planner_from_dict(task: Task, data: dict[str, Any]) -> Planner:
    from agent.planners.relative_value_iteration import RelativeValueIteration
    from agent.planners.uct import UctValueIteration
    from agent.planners.value_iteration import ValueIteration

    kinds: dict[str, Any] = {
        ValueIteration.kind: ValueIteration,
        UctValueIteration.kind: UctValueIteration,
        RelativeValueIteration.kind: RelativeValueIteration,
    }
    if data.get("kind") not in kinds:
        raise ValueError(f"unknown planner kind {data.get('kind')!r}")
    planner: Planner = kinds[data["kind"]].from_dict(task, data)
    return planner


def as_float_array(values: list[float]) -> FloatArray:
    return np.asarray(values, dtype=np.float64)
