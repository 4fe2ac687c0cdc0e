"""Grid-world tasks: Loop-Maze, the practice map, a 15 × 15 maze and experimenters' own maps,
read from text maps.

Map format (see ``maps/loop_maze.txt``): cells are 4 characters wide. A cell line holds
``|`` (a wall) or a space at column ``4x`` between cell ``x-1`` and ``x``, and the cell's
symbol at column ``4x + 2``: ``.`` an open cell, ``S`` start, ``G`` water (goal), ``F`` the pit,
``#`` not a state. The border line below a row holds ``---`` at columns ``4x+1 .. 4x+3`` when
there is a wall between that cell and the one below it.

The task knows nothing about learners (Gymnasium's split): it gives states, the real
transition of the environment, and the agent's *model* of it, which differs between the
episodic and the continuing variants.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cache
from importlib import resources
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

if TYPE_CHECKING:
    from agent.behaviours import TargetBehaviour

Cell = tuple[int, int]

ACTIONS: tuple[str, ...] = ("up", "down", "left", "right")
ACTION_DELTAS: tuple[Cell, ...] = ((0, -1), (0, 1), (-1, 0), (1, 0))
UP, DOWN, LEFT, RIGHT = range(4)
N_ACTIONS = len(ACTIONS)

IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]


@dataclass(frozen=True)
class MapProblem:
    """One thing wrong with a map's text, and where (1-based line and column, if known)."""

    message: str
    line: int | None = None
    column: int | None = None

    def __str__(self) -> str:
        if self.line is None:
            return self.message
        where = f"line {self.line}" + (f", column {self.column}" if self.column else "")
        return f"{where}: {self.message}"


class MapFormatError(ValueError):
    """The text of a map does not follow the documented format, or is not a task."""

    def __init__(self, name: str, problems: list[MapProblem]) -> None:
        self.problems = problems
        super().__init__(f"{name}: " + "; ".join(str(p) for p in problems))


MAX_MAP_SIDE = 30
"""Cells on a map's side at most (the page draws the whole map at once)."""


@dataclass(frozen=True)
class GridMap:
    """The geometry of a map: its size, open cells, walls and marked cells."""

    name: str
    width: int
    height: int
    open_cells: frozenset[Cell]
    walls: frozenset[frozenset[Cell]]
    start: Cell
    goal: Cell
    pit: Cell | None

    def blocked_between(self, a: Cell, b: Cell) -> bool:
        return frozenset((a, b)) in self.walls

    def move(self, cell: Cell, action: int, blocked: frozenset[Cell] = frozenset()) -> Cell:
        """Where ``action`` takes the agent from ``cell``; walls and blocked cells stop it."""
        dx, dy = ACTION_DELTAS[action]
        target = (cell[0] + dx, cell[1] + dy)
        if target not in self.open_cells or target in blocked:
            return cell
        if self.blocked_between(cell, target):
            return cell
        return target


def cell_position(cell: Cell) -> tuple[int, int]:
    """Where a cell's symbol is in the map's text: (line, column), 1-based."""
    return 2 * cell[1] + 2, 4 * cell[0] + 3


def parse_map(text: str, name: str = "map") -> GridMap:
    """A map from its text, checked: rectangular, known symbols, one start and one water, at
    most one pit, and the water reachable from every open cell. Every problem found is in
    the ``MapFormatError``, with its line and column."""
    problems: list[MapProblem] = []
    lines = [line.rstrip() for line in text.replace("\r\n", "\n").strip("\n").splitlines()]
    if len(lines) < 3 or len(lines) % 2 == 0:
        problems.append(
            MapProblem(
                f"a map is border and cell lines alternating, beginning and ending with a "
                f"border line: an odd number of lines, at least 3 (this has {len(lines)})"
            )
        )
        raise MapFormatError(name, problems)
    width = (len(lines[0]) - 1) // 4
    height = (len(lines) - 1) // 2
    if width < 1 or len(lines[0]) != 4 * width + 1 or lines[0] != "+---" * width + "+":
        problems.append(
            MapProblem("the top border must read +---+---+ … +, 4 characters a cell", 1, 1)
        )
        raise MapFormatError(name, problems)
    if width > MAX_MAP_SIDE or height > MAX_MAP_SIDE:
        problems.append(
            MapProblem(f"{width} × {height} cells: at most {MAX_MAP_SIDE} on a side", 1, 1)
        )
    for number, text_line in enumerate(lines, start=1):
        if len(text_line) != 4 * width + 1:
            problems.append(
                MapProblem(
                    f"{len(text_line)} characters where the top border has {4 * width + 1}: every "
                    "line of a map is as long as its top border (a map is rectangular)",
                    number,
                )
            )
    if problems:
        raise MapFormatError(name, problems)
    cells: dict[Cell, str] = {}
    walls: set[frozenset[Cell]] = set()
    for y in range(height):
        row = lines[2 * y + 1]
        below = lines[2 * y + 2]
        for x in range(width):
            cells[(x, y)] = row[4 * x + 2]
            if x > 0 and row[4 * x] == "|":
                walls.add(frozenset(((x - 1, y), (x, y))))
            if y < height - 1 and below[4 * x + 1 : 4 * x + 4] == "---":
                walls.add(frozenset(((x, y), (x, y + 1))))
    for cell, symbol in cells.items():
        if symbol not in ".SGF#":
            line, column = cell_position(cell)
            problems.append(
                MapProblem(
                    f"unknown cell symbol {symbol!r} at cell {cell}: use . S G F or #",
                    line,
                    column,
                )
            )
    marked = {symbol: [c for c, s in cells.items() if s == symbol] for symbol in "SGF"}
    for symbol, what in (("S", "start"), ("G", "water")):
        if len(marked[symbol]) != 1:
            found = ", ".join(str(c) for c in marked[symbol]) or "none"
            problems.append(MapProblem(f"needs exactly one '{symbol}' ({what}); found {found}"))
    if len(marked["F"]) > 1:
        found = ", ".join(str(c) for c in marked["F"])
        problems.append(MapProblem(f"at most one 'F' (pit); found {found}"))
    if problems:
        raise MapFormatError(name, problems)
    grid = GridMap(
        name=name,
        width=width,
        height=height,
        open_cells=frozenset(c for c, s in cells.items() if s != "#"),
        walls=frozenset(walls),
        start=marked["S"][0],
        goal=marked["G"][0],
        pit=marked["F"][0] if marked["F"] else None,
    )
    stranded = cells_that_cannot_reach_the_water(grid)
    if stranded:
        line, column = cell_position(stranded[0])
        listed = ", ".join(str(c) for c in stranded)
        raise MapFormatError(
            name,
            [
                MapProblem(
                    f"the water cannot be reached from {len(stranded)} open cell"
                    f"{'' if len(stranded) == 1 else 's'}: {listed} (open a wall, or mark "
                    "them # )",
                    line,
                    column,
                )
            ],
        )
    return grid


def cells_that_cannot_reach_the_water(grid: GridMap) -> list[Cell]:
    """Open cells from which no moves lead to the water, the pit counting as the way to the
    start it is (row by row)."""
    into: dict[Cell, list[Cell]] = {c: [] for c in grid.open_cells}
    for cell in grid.open_cells:
        if cell == grid.goal:
            continue
        targets = [grid.start] if cell == grid.pit else [grid.move(cell, a) for a in range(4)]
        for target in targets:
            into[target].append(cell)
    reached = {grid.goal}
    frontier = [grid.goal]
    while frontier:
        cell = frontier.pop()
        for source in into[cell]:
            if source not in reached:
                reached.add(source)
                frontier.append(source)
    return sorted(grid.open_cells - reached, key=lambda c: (c[1], c[0]))


MAP_NAMES: tuple[str, ...] = ("loop_maze", "practice", "big_maze")


@cache
def parsed_map(text: str, name: str) -> GridMap:
    return parse_map(text, name)


@cache
def load_map(name: str) -> GridMap:
    """A map shipped inside the package, by name (``MAP_NAMES``)."""
    if name not in MAP_NAMES:
        raise KeyError(f"unknown map {name!r}; known maps: {', '.join(MAP_NAMES)}")
    text = resources.files("agent").joinpath("maps", f"{name}.txt").read_text(encoding="utf-8")
    return parse_map(text, name)


@dataclass(frozen=True)
class TaskSpec:
    """Which task: the map and its variant. Plain data, so conditions can store it."""

    map_name: str = "loop_maze"
    """A shipped map (``MAP_NAMES``), or the name of the map in ``map_text``."""
    episodic: bool = False
    pit: bool = False
    blocked: tuple[Cell, ...] = ()
    map_text: str | None = None
    """An experimenter's own map, in the text format above, kept with every condition and
    run that uses it, so that its runs replay exactly."""
    behaviour: TargetBehaviour | None = None
    """What the trainers are asked to teach, if not the water by a shortest path
    (``agent.behaviours``); the learner never reads it."""

    def to_dict(self) -> dict[str, object]:
        data: dict[str, object] = {
            "map_name": self.map_name,
            "episodic": self.episodic,
            "pit": self.pit,
            "blocked": [list(c) for c in self.blocked],
        }
        if self.map_text is not None:
            data["map_text"] = self.map_text
        if self.behaviour is not None:
            data["behaviour"] = self.behaviour.to_dict()
        return data

    @property
    def grid(self) -> GridMap:
        """The map (parsed once per text)."""
        if self.map_text is None:
            return load_map(self.map_name)
        return parsed_map(self.map_text, self.map_name)

    @classmethod
    def from_dict(cls, data: dict[str, object]) -> TaskSpec:
        blocked = data.get("blocked", [])
        assert isinstance(blocked, list)
        return cls(
            map_name=str(data.get("map_name", "loop_maze")),
            episodic=bool(data.get("episodic", False)),
            pit=bool(data.get("pit", False)),
            blocked=tuple((int(c[0]), int(c[1])) for c in blocked),
            map_text=str(data["map_text"]) if data.get("map_text") is not None else None,
            behaviour=behaviour_from_dict(data.get("behaviour")),
        )


def behaviour_from_dict(data: Any) -> TargetBehaviour | None:
    from agent.behaviours import TargetBehaviour

    return None if data is None else TargetBehaviour.from_dict(data)


@dataclass(frozen=True, eq=False)
class Task:
    """A map with a variant, as integer-indexed tables for learners and planners.

    ``env_next[s, a]`` is where the real environment moves; reaching a terminal state (the
    water, or the pit when present) ends the episode and the agent reappears at the start.
    ``model_next[s, a]`` is the agent's model: in the episodic variant terminal states are
    absorbing (value 0); in the continuing variant a move into one is a move to the start,
    as in the authors' code, which changes only the agent's transition model.
    """

    spec: TaskSpec
    grid: GridMap
    cells: tuple[Cell, ...]
    index: dict[Cell, int]
    env_next: IntArray
    model_next: IntArray
    terminal: BoolArray
    absorbing: BoolArray
    start: int
    goal: int
    pit: int | None = field(default=None)

    @property
    def n_states(self) -> int:
        return len(self.cells)

    def is_terminal(self, state: int) -> bool:
        return bool(self.terminal[state])

    def position_after(self, state: int, action: int) -> int:
        """Where the agent stands for its next action: the start after reaching a terminal."""
        landed = int(self.env_next[state, action])
        return self.start if self.terminal[landed] else landed

    def state_of(self, cell: Cell) -> int:
        return self.index[cell]


def make_task(spec: TaskSpec, grid: GridMap | None = None) -> Task:
    """Build the task tables; ``grid`` overrides the shipped map named by the spec."""
    grid = grid if grid is not None else spec.grid
    blocked = frozenset(spec.blocked)
    for cell in blocked:
        if cell not in grid.open_cells or cell in (grid.start, grid.goal):
            raise ValueError(f"cannot block {cell}: not an open, unmarked cell of {grid.name}")
    cells = tuple(
        sorted((c for c in grid.open_cells if c not in blocked), key=lambda c: (c[1], c[0]))
    )
    index = {c: i for i, c in enumerate(cells)}
    pit_cell = grid.pit if spec.pit else None
    if spec.pit and pit_cell is None:
        raise ValueError(f"map {grid.name} has no pit")
    terminal = np.zeros(len(cells), dtype=np.bool_)
    terminal[index[grid.goal]] = True
    if pit_cell is not None:
        terminal[index[pit_cell]] = True
    env_next = np.array(
        [[index[grid.move(c, a, blocked)] for a in range(N_ACTIONS)] for c in cells],
        dtype=np.int64,
    )
    start = index[grid.start]
    if spec.episodic:
        model_next = env_next.copy()
        absorbing = terminal.copy()
    else:
        model_next = np.where(terminal[env_next], start, env_next)
        absorbing = np.zeros(len(cells), dtype=np.bool_)
    return Task(
        spec=spec,
        grid=grid,
        cells=cells,
        index=index,
        env_next=env_next,
        model_next=model_next,
        terminal=terminal,
        absorbing=absorbing,
        start=start,
        goal=index[grid.goal],
        pit=index[pit_cell] if pit_cell is not None else None,
    )


def shortest_path_lengths(task: Task, target: int) -> IntArray:
    """Number of real moves from every state to ``target`` (-1 if unreachable).

    Breadth-first search backwards over the environment's transitions; terminal states other
    than the target end the episode, so paths do not pass through them.
    """
    n = task.n_states
    into: list[list[int]] = [[] for _ in range(n)]
    for s in range(n):
        if task.terminal[s] and s != target:
            continue
        for a in range(N_ACTIONS):
            s2 = int(task.env_next[s, a])
            if s2 != s:
                into[s2].append(s)
    dist = np.full(n, -1, dtype=np.int64)
    dist[target] = 0
    frontier = [target]
    while frontier:
        nxt: list[int] = []
        for s2 in frontier:
            for s in into[s2]:
                if dist[s] == -1:
                    dist[s] = dist[s2] + 1
                    nxt.append(s)
        frontier = nxt
    return dist


def optimal_actions(task: Task, target: int | None = None) -> list[list[int]]:
    """For each state, the actions that start a shortest path to ``target`` (default: goal)."""
    goal = task.goal if target is None else target
    dist = shortest_path_lengths(task, goal)
    result: list[list[int]] = []
    for s in range(task.n_states):
        if s == goal or dist[s] < 0:
            result.append([])
            continue
        result.append(
            [
                a
                for a in range(N_ACTIONS)
                if dist[int(task.env_next[s, a])] == dist[s] - 1 and int(task.env_next[s, a]) != s
            ]
        )
    return result


def wanted_actions(task: Task) -> list[list[int] | None]:
    """For each state, the moves its trainer wants: those starting a shortest path to the
    water, or the task's target behaviour's move (None where the behaviour does not judge)."""
    behaviour = task.spec.behaviour
    if behaviour is None:
        return list(optimal_actions(task))
    wanted = dict(behaviour.wanted)
    return [[wanted[cell]] if cell in wanted else None for cell in task.cells]
