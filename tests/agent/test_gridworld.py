from __future__ import annotations

import pytest

from agent.gridworld import (
    DOWN,
    LEFT,
    RIGHT,
    UP,
    MapFormatError,
    Task,
    TaskSpec,
    load_map,
    make_task,
    optimal_actions,
    parse_map,
    shortest_path_lengths,
)

OFF_PATH = {(2, 1), (3, 1), (4, 1), (2, 2), (2, 3), (3, 3), (4, 3), (2, 4), (3, 4), (4, 4)}


def count_shortest_paths(task: Task, source: int, target: int) -> int:
    dist = shortest_path_lengths(task, target)
    memo: dict[int, int] = {target: 1}

    def count(s: int) -> int:
        if s not in memo:
            memo[s] = sum(
                count(int(task.env_next[s, a]))
                for a in range(4)
                if dist[int(task.env_next[s, a])] == dist[s] - 1 and int(task.env_next[s, a]) != s
            )
        return memo[s]

    return count(source)


def follow_shortest_path(task: Task) -> tuple[list[int], list[tuple[int, int]]]:
    actions, cells = [], [task.cells[task.start]]
    s = task.start
    best = optimal_actions(task)
    while s != task.goal:
        (a,) = best[s]
        actions.append(a)
        s = int(task.env_next[s, a])
        cells.append(task.cells[s])
    return actions, cells


def test_loop_maze_has_30_states_and_marked_cells() -> None:
    grid = load_map("loop_maze")
    assert (grid.width, grid.height) == (6, 6)
    assert len(grid.open_cells) == 30
    assert (grid.start, grid.goal, grid.pit) == ((4, 0), (5, 0), (3, 4))
    assert make_task(TaskSpec()).n_states == 30


def test_unique_shortest_path_is_19_actions_left_down_right_up(loop_maze: Task) -> None:
    assert shortest_path_lengths(loop_maze, loop_maze.goal)[loop_maze.start] == 19
    assert count_shortest_paths(loop_maze, loop_maze.start, loop_maze.goal) == 1
    actions, _ = follow_shortest_path(loop_maze)
    assert actions == [LEFT] * 4 + [DOWN] * 5 + [RIGHT] * 5 + [UP] * 5


def test_the_ten_off_path_states(loop_maze: Task) -> None:
    _, path_cells = follow_shortest_path(loop_maze)
    assert set(loop_maze.cells) - set(path_cells) == OFF_PATH


def test_blocking_5_2_lengthens_path_to_25_and_two_pairs_led_into_it(loop_maze: Task) -> None:
    into = {
        (loop_maze.cells[s], a)
        for s in range(loop_maze.n_states)
        for a in range(4)
        if loop_maze.cells[int(loop_maze.env_next[s, a])] == (5, 2) and loop_maze.cells[s] != (5, 2)
    }
    assert into == {((5, 1), DOWN), ((5, 3), UP)}
    blocked = make_task(TaskSpec(blocked=((5, 2),)))
    assert blocked.n_states == 29
    assert shortest_path_lengths(blocked, blocked.goal)[blocked.start] == 25


def test_pit_is_17_actions_from_start_closer_than_goal() -> None:
    task = make_task(TaskSpec(pit=True))
    assert task.pit is not None and task.cells[task.pit] == (3, 4)
    assert shortest_path_lengths(task, task.pit)[task.start] == 17


def test_moves_into_walls_and_off_grid_stay_in_place(loop_maze: Task) -> None:
    s = loop_maze.state_of((4, 0))
    assert loop_maze.cells[int(loop_maze.env_next[s, RIGHT])] == (4, 0)  # wall to G
    assert loop_maze.cells[int(loop_maze.env_next[s, UP])] == (4, 0)  # off the grid
    assert loop_maze.cells[int(loop_maze.env_next[s, DOWN])] == (4, 0)  # wall below
    corner = loop_maze.state_of((0, 1))
    assert loop_maze.cells[int(loop_maze.env_next[corner, RIGHT])] == (0, 1)  # '#' cell


@pytest.mark.parametrize("pit", [False, True])
def test_episodic_terminals_absorb_and_continuing_model_returns_to_start(pit: bool) -> None:
    episodic = make_task(TaskSpec(episodic=True, pit=pit))
    continuing = make_task(TaskSpec(episodic=False, pit=pit))
    before_goal = episodic.state_of((5, 1))
    assert int(episodic.model_next[before_goal, UP]) == episodic.goal
    assert bool(episodic.absorbing[episodic.goal])
    assert int(continuing.model_next[before_goal, UP]) == continuing.start
    assert not continuing.absorbing.any()
    for task in (episodic, continuing):  # the display is the same in both variants
        assert int(task.env_next[before_goal, UP]) == task.goal
        assert task.position_after(before_goal, UP) == task.start
    if pit:
        beside_pit = episodic.state_of((4, 4))
        assert episodic.pit is not None and bool(episodic.absorbing[episodic.pit])
        assert int(continuing.model_next[beside_pit, LEFT]) == continuing.start
    else:
        assert not episodic.absorbing[episodic.state_of((3, 4))]


def test_practice_map_loads_and_goal_is_reachable() -> None:
    task = make_task(TaskSpec(map_name="practice", episodic=True))
    assert shortest_path_lengths(task, task.goal)[task.start] > 0


def test_malformed_maps_are_refused() -> None:
    with pytest.raises(MapFormatError):
        parse_map("+---+\n| S |\n+---+\n")  # no goal
    with pytest.raises(MapFormatError):
        parse_map("+---+---+\n| S   X |\n+---+---+\n")
    with pytest.raises(KeyError):
        load_map("nowhere")
    with pytest.raises(ValueError, match="cannot block"):
        make_task(TaskSpec(blocked=((1, 1),)))
