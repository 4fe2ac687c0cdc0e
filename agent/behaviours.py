"""Target behaviours: what an experiment teaches, as the moves wanted in each cell of its map
(003 taught one robot five behaviours by reward alone: "go to", "keep conservative
distance", …). The default behaviour is the papers' task, going to the water by a shortest
path. A behaviour is written like its map (``agent.gridworld``'s format: only the cell
symbols count, walls may be copied or left out): ``^ v < >`` the move wanted in that cell,
any other symbol (``.`` ``S`` ``G`` ``F`` ``#``) a cell the behaviour does not judge.

The learner never sees a behaviour; the simulated trainers reward its moves and punish the
others in the cells it judges, and the analysis measures how far the agent's greedy policy
agrees with it over training.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from agent.gridworld import (
    ACTIONS,
    DOWN,
    LEFT,
    RIGHT,
    UP,
    Cell,
    GridMap,
    MapFormatError,
    MapProblem,
    cell_position,
)

ARROWS: dict[str, int] = {"^": UP, "v": DOWN, "<": LEFT, ">": RIGHT}


@dataclass(frozen=True)
class TargetBehaviour:
    name: str
    """Short, as the analysis names it."""
    description: str
    """What participants are asked to teach, in a sentence, shown in the instructions."""
    wanted: tuple[tuple[Cell, int], ...]
    """The cells the behaviour judges and the move wanted in each, row by row."""

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "description": self.description,
            "wanted": [[x, y, ACTIONS[a]] for (x, y), a in self.wanted],
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TargetBehaviour:
        wanted = tuple(((int(x), int(y)), ACTIONS.index(a)) for x, y, a in data["wanted"])
        return cls(str(data["name"]), str(data["description"]), wanted)


def parse_behaviour(text: str, grid: GridMap, name: str, description: str) -> TargetBehaviour:
    """A behaviour from its text, on ``grid``: as many lines as the map, every arrow on an
    open cell, at least one arrow. Every problem is in the ``MapFormatError``, with where."""
    lines = [line.rstrip() for line in text.replace("\r\n", "\n").strip("\n").splitlines()]
    problems: list[MapProblem] = []
    if len(lines) != 2 * grid.height + 1:
        problems.append(
            MapProblem(
                f"{len(lines)} lines where the map has {2 * grid.height + 1}: write the "
                "behaviour on a copy of the map"
            )
        )
        raise MapFormatError(name, problems)
    wanted: list[tuple[Cell, int]] = []
    for y in range(grid.height):
        row = lines[2 * y + 1].ljust(4 * grid.width + 1)
        for x in range(grid.width):
            symbol = row[4 * x + 2]
            if symbol in ARROWS:
                if (x, y) not in grid.open_cells:
                    line, column = cell_position((x, y))
                    problems.append(
                        MapProblem(f"an arrow on {(x, y)}, which is not a cell", line, column)
                    )
                else:
                    wanted.append(((x, y), ARROWS[symbol]))
    if not wanted and not problems:
        problems.append(MapProblem("no arrow: mark the move wanted in a cell with ^ v < or >"))
    if problems:
        raise MapFormatError(name, problems)
    if not description.strip():
        raise MapFormatError(name, [MapProblem("say in a sentence what participants teach")])
    return TargetBehaviour(name, description.strip(), tuple(wanted))


def agreement(behaviour: TargetBehaviour, greedy: Callable[[Cell], list[int]]) -> float:
    """The share of the cells the behaviour judges where the agent's greedy choice is the
    wanted move (``greedy``: the cell's greedy actions; a tie counts the share of them
    that are wanted, as the agent breaks it at random)."""
    total = 0.0
    for cell, move in behaviour.wanted:
        chosen = greedy(cell)
        total += sum(a == move for a in chosen) / len(chosen)
    return total / len(behaviour.wanted)
