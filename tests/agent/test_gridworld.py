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


def problems_of(text: str) -> list[str]:
    with pytest.raises(MapFormatError) as refused:
        parse_map(text, "mine")
    return [str(p) for p in refused.value.problems]


def test_a_map_is_refused_with_what_is_wrong_and_where() -> None:
    ragged = "+---+---+\n| S   G |\n+---+--+\n"
    assert problems_of(ragged) == [
        "line 3: 8 characters where the top border has 9: every line of a map is as long as "
        "its top border (a map is rectangular)"
    ]
    assert problems_of("+---+---+\n| S   X |\n+---+---+\n") == [
        "line 2, column 7: unknown cell symbol 'X' at cell (1, 0): use . S G F or #",
        "needs exactly one 'G' (water); found none",
    ]
    two_starts = "+---+---+---+\n| S   S   G |\n+---+---+---+\n"
    assert problems_of(two_starts) == ["needs exactly one 'S' (start); found (0, 0), (1, 0)"]
    # (2, 0) and (2, 1) are walled off from the water; the problem points at the first
    walled = "+---+---+---+\n| S   G | . |\n+   +   +   +\n| .   . | . |\n+---+---+---+\n"
    assert problems_of(walled) == [
        "line 2, column 11: the water cannot be reached from 2 open cells: (2, 0), (2, 1) "
        "(open a wall, or mark them # )"
    ]
    assert problems_of("+---+\n") == [
        "a map is border and cell lines alternating, beginning and ending with a border "
        "line: an odd number of lines, at least 3 (this has 1)"
    ]


def test_a_cell_behind_the_pit_reaches_the_water_by_the_start() -> None:
    # (2, 0) is entered only from the pit's side: the pit sends the agent to the start
    through_pit = "+---+---+---+\n| S   F   . |\n+   +---+---+\n| G |#######|\n+---+---+---+\n"
    grid = parse_map(through_pit, "pit")
    assert grid.pit == (1, 0) and grid.goal == (0, 1)


def test_an_experimenters_map_travels_with_its_spec() -> None:
    text = "+---+---+---+\n| S   .   G |\n+---+---+---+\n"
    spec = TaskSpec(map_name="corridor", map_text=text, episodic=True)
    again = TaskSpec.from_dict(spec.to_dict())
    assert again == spec
    task = make_task(again)
    assert task.grid.width == 3 and shortest_path_lengths(task, task.goal)[task.start] == 2
    assert "map_text" not in TaskSpec().to_dict()  # shipped maps are stored as before


def test_the_big_maze_defeats_40_sweeps_a_step() -> None:
    """000's question about locally biased updates matters where full sweeps do not settle
    in a step: from zero values with Ĥ = −1 for every move (so V is minus the discounted
    distance), the greedy policy of in-place sweeps is optimal everywhere only after 54."""
    import numpy as np

    from agent.planners.kernels import value_iteration_sweeps
    from agent.planners.value_iteration import sweep_order

    task = make_task(TaskSpec(map_name="big_maze", episodic=True))
    assert (task.grid.width, task.grid.height, task.n_states) == (15, 15, 225)
    assert shortest_path_lengths(task, task.goal)[task.start] == 34
    H = np.full((task.n_states, 4), -1.0)
    best = optimal_actions(task)

    def greedy_is_optimal(V: np.ndarray) -> bool:
        q = H + 0.99 * V[task.model_next]
        return all(
            set(np.flatnonzero(q[s] >= q[s].max() - 1e-12)) <= set(best[s])
            for s in range(task.n_states)
            if best[s]
        )

    needed = {}
    for order in ("columns", "rows"):  # the released code's sweep order, and row by row
        V = np.zeros(task.n_states)
        sweeps = 0
        while not greedy_is_optimal(V):
            value_iteration_sweeps(
                V, H, task.model_next, task.absorbing, 0.99, 1, sweep_order(task, order)
            )
            sweeps += 1
        needed[order] = sweeps
    assert needed == {"columns": 54, "rows": 54}
