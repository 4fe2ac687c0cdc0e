"""Small maps and helpers shared by the agent tests."""

from __future__ import annotations

import pytest

from agent.gridworld import Task, TaskSpec, make_task, parse_map

# 3 x 2, a wall between (0,0) and (0,1): small enough to enumerate all 4^6 policies.
TINY_MAP = """
+---+---+---+
| S   .   G |
+---+   +   +
| .   .   . |
+---+---+---+
"""


def tiny_task(episodic: bool) -> Task:
    return make_task(TaskSpec(map_name="tiny", episodic=episodic), parse_map(TINY_MAP, "tiny"))


@pytest.fixture
def loop_maze() -> Task:
    return make_task(TaskSpec())
