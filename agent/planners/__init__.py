"""Planners on the learned reward model Ĥ: VI-TAMER, aVI-TAMER and RVI-TAMER."""

from agent.planners.base import Planner
from agent.planners.registry import PLANNERS, build_planner, planner_from_dict
from agent.planners.relative_value_iteration import RelativeValueIteration
from agent.planners.uct import UctValueIteration
from agent.planners.value_iteration import ValueIteration

__all__ = [
    "PLANNERS",
    "Planner",
    "RelativeValueIteration",
    "UctValueIteration",
    "ValueIteration",
    "build_planner",
    "planner_from_dict",
]
