"""An experimenter's own map: read from a form or a file, checked, described.

One place for what the admin page's map editor, its preview and ``kermitbot map check`` say
about a map, so that they agree: the problems (each with its line and column), or a
summary of the task it makes."""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any

from agent.behaviours import TargetBehaviour, parse_behaviour
from agent.gridworld import (
    GridMap,
    MapFormatError,
    TaskSpec,
    load_map,
    make_task,
    parse_map,
    shortest_path_lengths,
)
from agent.posttraining import blocked_path_setting, off_path_cells

MAX_MAP_CHARACTERS = 20_000
"""The text of a 30 × 30 map is under 4,000 characters."""
MAP_NAME = re.compile(r"^[a-z0-9_-]{1,40}$")


class MapRefusedError(ValueError):
    """A map that cannot be used, and every reason why."""

    def __init__(self, problems: list[str]) -> None:
        self.problems = problems
        super().__init__("; ".join(problems))


@dataclass(frozen=True)
class CheckedMap:
    name: str
    text: str
    grid: GridMap

    @property
    def named_text(self) -> tuple[str, str]:
        """(name, text), as an experiment stores the map."""
        return self.name, self.text

    def summary(self) -> dict[str, Any]:
        """What an experimenter wants to know of the task the map makes."""
        spec = TaskSpec(map_name=self.name, map_text=self.text)
        task = make_task(spec)
        blocked = blocked_path_setting(spec)
        return {
            "size": [self.grid.width, self.grid.height],
            "states": task.n_states,
            "start": list(self.grid.start),
            "water": list(self.grid.goal),
            "pit": list(self.grid.pit) if self.grid.pit else None,
            "shortest_path": int(shortest_path_lengths(task, task.goal)[task.start]),
            "off_path_states": len(off_path_cells(spec)),
            "blocked_path_cell": list(blocked[0]) if blocked else None,
        }

    def describe(self) -> list[str]:
        s = self.summary()
        pit = f", pit at {tuple(s['pit'])}" if s["pit"] else ", no pit"
        blocked = (
            f"blocked-path test blocks {tuple(s['blocked_path_cell'])}"
            if s["blocked_path_cell"]
            else "blocking no cell lengthens the way and leaves the water reachable: no "
            "blocked-path test"
        )
        return [
            f"{self.name}: {s['size'][0]} × {s['size'][1]} cells, {s['states']} states; "
            f"start {tuple(s['start'])}, water {tuple(s['water'])}{pit}",
            f"shortest path {s['shortest_path']} moves; {s['off_path_states']} starts off every "
            f"shortest path for the off-path test; {blocked}",
        ]


def check_map(name: str, text: str) -> CheckedMap:
    """The map as given, or ``MapRefusedError`` with every problem (where it is, what is wrong)."""
    name = name.strip() or "custom"
    problems = []
    if not MAP_NAME.match(name):
        problems.append(f"the map's name {name!r}: 1 to 40 lower-case letters, digits, - or _")
    if len(text) > MAX_MAP_CHARACTERS:
        problems.append(f"the map is {len(text):,} characters; at most {MAX_MAP_CHARACTERS:,}")
    if problems:
        raise MapRefusedError(problems)
    try:
        grid = parse_map(text, name)
    except MapFormatError as error:
        raise MapRefusedError([str(p) for p in error.problems]) from error
    return CheckedMap(name, text.replace("\r\n", "\n"), grid)


def check_behaviour(
    text: str, description: str, grid: GridMap | None = None, name: str = "behaviour"
) -> TargetBehaviour:
    """A target behaviour on ``grid`` (Loop-Maze if None), or ``MapRefusedError`` with every
    problem and where it is."""
    if len(text) > MAX_MAP_CHARACTERS:
        raise MapRefusedError([f"the behaviour is longer than {MAX_MAP_CHARACTERS:,} characters"])
    try:
        return parse_behaviour(text, grid or load_map("loop_maze"), name, description)
    except MapFormatError as error:
        raise MapRefusedError([f"the behaviour: {p}" for p in error.problems]) from error
