"""Loop-Maze and every experimenter's map as Gymnasium environments, for the RL community's
tools (and for the Minari datasets ``analysis export --format minari`` writes).

``gymnasium.make("Kermitbot/LoopMaze-v0")`` is the papers' task; ``gymnasium.make(
"Kermitbot/GridWorld-v0", task=spec.to_dict())`` is any ``agent.gridworld.TaskSpec``: a
shipped map or an experimenter's own (``map_text``), with or without the pit, cells blocked.

The environment is the task the participants saw, not the learner's model of it:

- an observation is the robot's cell, as the task's state index (``Discrete(n)``; cells are
  numbered row by row, ``task.cells`` names them); ``info["cell"]`` gives its (x, y);
- an action is one of ``agent.gridworld.ACTIONS`` (up, down, left, right); a move into a
  wall leaves the robot where it was;
- each move costs −1 (the participants were asked to teach the robot to find the water as
  fast as possible; the papers count steps to the water); the learner never sees it;
- the episode ends (``terminated``) when the robot reaches the water, or the pit where there
  is one (``info["goal"]``, ``info["pit"]``). In the study the robot then reappears at the
  start, and a run goes on for its number of steps: one run is several episodes. Whether the
  task is "episodic" or "continuing" changes only the agent's model (``agent.gridworld.Task``),
  not what happens, so both variants make the same environment.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from agent.gridworld import N_ACTIONS, Task, TaskSpec, make_task
from agent.timing import STEP_S

LOOP_MAZE_ID = "Kermitbot/LoopMaze-v0"
GRID_WORLD_ID = "Kermitbot/GridWorld-v0"
MAX_EPISODE_STEPS = 450
"""A time limit for learners that never find the water: the longest training run of the
papers' experiments (failure-state's 450 steps)."""
STEP_COST = -1.0


class GridWorldEnv(gymnasium.Env[np.int64, np.int64]):
    """One of the study's tasks; ``task``: a ``TaskSpec.to_dict()`` (default Loop-Maze)."""

    # a frame a step, at the study's step period
    metadata: dict[str, Any] = {"render_modes": ["ansi"], "render_fps": 1 / STEP_S}  # noqa: RUF012

    def __init__(self, task: dict[str, Any] | None = None, render_mode: str | None = None):
        spec = TaskSpec.from_dict(task) if task is not None else TaskSpec()
        self.task: Task = make_task(spec)
        self.observation_space = spaces.Discrete(self.task.n_states)
        self.action_space = spaces.Discrete(N_ACTIONS)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode {render_mode!r}: only 'ansi'")
        self.render_mode = render_mode
        self.state = self.task.start

    def _info(self, goal: bool = False, pit: bool = False) -> dict[str, Any]:
        return {"cell": self.task.cells[self.state], "goal": goal, "pit": pit}

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.int64, dict[str, Any]]:
        super().reset(seed=seed)  # nothing here is random; seeded for the checker's sake
        self.state = self.task.start
        return np.int64(self.state), self._info()

    def step(self, action: np.int64) -> tuple[np.int64, float, bool, bool, dict[str, Any]]:
        if not self.action_space.contains(action):
            raise ValueError(f"not an action of this task: {action!r}")
        self.state = int(self.task.env_next[self.state, int(action)])
        goal = self.state == self.task.goal
        pit = self.state == self.task.pit
        return np.int64(self.state), STEP_COST, goal or pit, False, self._info(goal, pit)

    def render(self) -> str | None:
        if self.render_mode != "ansi":
            return None
        grid, robot = self.task.grid, self.task.cells[self.state]
        rows = []
        for y in range(grid.height):
            row = ""
            for x in range(grid.width):
                cell = (x, y)
                row += (
                    "R"
                    if cell == robot
                    else "G"
                    if cell == grid.goal
                    else "F"
                    if cell == grid.pit and self.task.pit is not None
                    else "."
                    if cell in self.task.index
                    else "#"
                )
            rows.append(row)
        return "\n".join(rows)


def register() -> None:
    """Register both ids, once."""
    entry = f"{__name__}:GridWorldEnv"
    for env_id in (LOOP_MAZE_ID, GRID_WORLD_ID):  # the second takes ``task=``
        if env_id not in gymnasium.registry:
            gymnasium.register(env_id, entry_point=entry, max_episode_steps=MAX_EPISODE_STEPS)


register()
