"""The planners a condition can name (``LearnerConfig.algorithm``): each algorithm's title,
its planner class and how a learner's configuration builds it. A new planner is a class with
the ``Planner`` interface, an entry here and its name in ``agent.config.Algorithm``."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from agent.gridworld import Task
from agent.planners.base import Planner
from agent.planners.relative_value_iteration import RelativeValueIteration
from agent.planners.uct import UctValueIteration
from agent.planners.value_iteration import ValueIteration
from agent.stored import planner_snapshot

if TYPE_CHECKING:
    from agent.config import LearnerConfig


@dataclass(frozen=True)
class PlannerEntry:
    algorithm: str
    title: str
    planner: Any
    """The class: its ``kind`` is ``algorithm``, its ``from_dict`` restores a snapshot."""
    build: Callable[[Task, LearnerConfig], Planner]


PLANNERS: dict[str, PlannerEntry] = {
    entry.algorithm: entry
    for entry in (
        PlannerEntry(
            "vi",
            "VI-TAMER",
            ValueIteration,
            lambda task, c: ValueIteration(
                task,
                c.gamma,
                c.vi_sweeps_per_step,
                sweep_interval_s=c.vi_sweep_interval_s,
                order=c.vi_sweep_order,
            ),
        ),
        PlannerEntry(
            "avi",
            "aVI-TAMER",
            UctValueIteration,
            lambda task, c: UctValueIteration(
                task,
                c.gamma,
                c.avi_trajectories_per_step,
                c.avi_depth,
                c.ucb_constant,
                updates_per_step=c.avi_updates_per_step,
                at_gamma_one=c.ucb_at_gamma_1,
            ),
        ),
        PlannerEntry(
            "rvi",
            "RVI-TAMER",
            RelativeValueIteration,
            lambda task, c: RelativeValueIteration(task, c.vi_sweeps_per_step, c.rvi_step_size),
        ),
    )
}


def build_planner(task: Task, config: LearnerConfig) -> Planner:
    return PLANNERS[config.algorithm].build(task, config)


def planner_from_dict(task: Task, data: dict[str, Any]) -> Planner:
    entry = PLANNERS.get(str(data.get("kind")))
    if entry is None:
        raise ValueError(f"unknown planner kind {data.get('kind')!r}")
    planner: Planner = entry.planner.from_dict(task, planner_snapshot(data))
    return planner


def algorithm_title(algorithm: str) -> str:
    return PLANNERS[algorithm].title if algorithm in PLANNERS else algorithm
