"""Figure 11 of the main paper: value functions learned by VI-TAMER and aVI-TAMER from one
logged training session (same experience, same Ĥ), stopped at the first step at which Ĥ's
greedy policy is the task-optimal path."""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

from agent.config import LearnerConfig
from agent.engine import RunSpec
from agent.gridworld import Cell, GridMap, make_task, shortest_path_lengths
from agent.learner import Learner
from agent.posttraining import greedy_reward_path_is_optimal
from agent.replay import drive_logged_moves

VI_SWEEPS = 2000
AVI_TRAJECTORIES = 1000
"""Planning trajectories per step of the aVI-TAMER value function (Figure 11: 1,000)."""


@dataclass
class HeatMap:
    run_id: int
    stop_step: int
    agent_cell: Cell
    time_to_first_goal: int | None
    vi: dict[Cell, float]
    avi: dict[Cell, float]
    grid: GridMap
    """The map the values are drawn on (its walls and blocked cells)."""
    pit: Cell | None
    """The failure cell, when the run's task had one."""


def heat_map(
    run: dict[str, Any],
    steps: list[dict[str, Any]],
    presses: list[dict[str, Any]],
    time_to_goal: int | None,
) -> HeatMap | None:
    spec = RunSpec.from_dict(run["run_spec"])
    task = make_task(spec.task)
    optimal = int(shortest_path_lengths(task, task.goal)[task.start])
    vi_config = replace(
        spec.learner, algorithm="vi", vi_sweep_interval_s=None, vi_sweeps_per_step=VI_SWEEPS
    )
    # an aVI-TAMER run keeps its own UCB constant and depth; others take the defaults
    avi_settings = spec.learner if spec.learner.algorithm == "avi" else LearnerConfig()
    avi_config = replace(
        spec.learner,
        algorithm="avi",
        avi_trajectories_per_step=AVI_TRAJECTORIES,
        avi_updates_per_step=None,
        avi_depth=avi_settings.avi_depth,
        ucb_constant=avi_settings.ucb_constant,
    )
    learners = [
        Learner(task, vi_config, run["seed"], spec.timing),
        Learner(task, avi_config, run["seed"], spec.timing),
    ]
    for step, (state, action) in enumerate(drive_logged_moves(task, learners, steps, presses)):
        if greedy_reward_path_is_optimal(task, learners[0].H, optimal):
            after = task.position_after(state, action)
            return HeatMap(
                run["id"],
                step,
                task.cells[after],
                time_to_goal,
                dict(zip(task.cells, learners[0].state_values().tolist(), strict=True)),
                dict(zip(task.cells, learners[1].state_values().tolist(), strict=True)),
                task.grid,
                None if task.pit is None else task.cells[task.pit],
            )
    return None
