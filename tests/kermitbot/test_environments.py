"""The study's tasks as Gymnasium environments: Gymnasium's own checker passes them, and
they move as the study's task does."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from agent.gridworld import ACTIONS, TaskSpec, make_task, optimal_actions, shortest_path_lengths
from kermitbot.environments import GRID_WORLD_ID, LOOP_MAZE_ID, GridWorldEnv

OWN_MAP = """\
+---+---+---+---+
| S   .   .   . |
+   +---+---+   +
| . |#######| . |
+   +---+---+   +
| .   .   .   G |
+---+---+---+---+
"""


@pytest.mark.parametrize(
    "make",
    [
        lambda: gymnasium.make(LOOP_MAZE_ID),
        lambda: gymnasium.make(GRID_WORLD_ID, task=TaskSpec(pit=True).to_dict()),
        lambda: gymnasium.make(
            GRID_WORLD_ID, task=TaskSpec(map_name="own", map_text=OWN_MAP).to_dict()
        ),
    ],
    ids=["loop-maze", "with-the-pit", "an-experimenters-map"],
)
def test_gymnasiums_checker_passes_every_kind_of_task(make: object) -> None:
    env = make()  # type: ignore[operator]
    check_env(env.unwrapped)
    env.close()


def test_a_shortest_path_reaches_the_water_in_the_papers_number_of_moves() -> None:
    env = gymnasium.make(LOOP_MAZE_ID)
    task = make_task(TaskSpec())
    state, info = env.reset(seed=0)
    assert info["cell"] == (4, 0) and state == task.start  # S, the start
    best = optimal_actions(task)
    total, moves, terminated = 0.0, 0, False
    while not terminated:
        state, reward, terminated, truncated, info = env.step(np.int64(best[int(state)][0]))
        total += float(reward)
        moves += 1
        assert not truncated
    assert info["goal"] and info["cell"] == (5, 0)
    assert moves == shortest_path_lengths(task, task.goal)[task.start] == 19
    assert total == -19.0


def test_walls_hold_and_the_pit_ends_an_episode_as_a_failure() -> None:
    env = gymnasium.make(GRID_WORLD_ID, task=TaskSpec(pit=True).to_dict())
    env.reset()
    # from the start (4, 0), up is the maze's edge: the robot stays
    _, _, terminated, _, info = env.step(np.int64(ACTIONS.index("up")))
    assert info["cell"] == (4, 0) and not terminated
    inner = env.unwrapped
    assert isinstance(inner, GridWorldEnv)
    inner.state = inner.task.index[(3, 3)]  # above the pit at F = (3, 4)
    _, _, terminated, _, info = env.step(np.int64(ACTIONS.index("down")))
    assert terminated and info["pit"] and not info["goal"] and info["cell"] == (3, 4)


def test_the_time_limit_is_the_longest_training_run() -> None:
    env = gymnasium.make(LOOP_MAZE_ID)
    env.reset()
    truncated, steps = False, 0
    while not truncated:  # into the top edge, for ever
        _, _, terminated, truncated, _ = env.step(np.int64(ACTIONS.index("up")))
        assert not terminated
        steps += 1
    assert steps == 450


def test_the_ansi_picture_is_the_map() -> None:
    env = gymnasium.make(LOOP_MAZE_ID, render_mode="ansi")
    env.reset()
    picture = env.render()
    assert isinstance(picture, str)
    rows = picture.splitlines()
    assert rows[0][4:] == "RG" and len(rows) == 6 and all(len(r) == 6 for r in rows)
    assert sum(r.count("#") for r in rows) == 6  # 30 of 36 cells are states
