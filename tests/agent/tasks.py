"""Small tasks for the agent tests."""

from __future__ import annotations

from agent.gridworld import Task, TaskSpec, make_task, parse_map

TINY_MAP = """
+---+---+---+
| S   .   G |
+---+   +   +
| .   .   . |
+---+---+---+
"""


def tiny_task(episodic: bool) -> Task:
    return make_task(TaskSpec(map_name="tiny", episodic=episodic), parse_map(TINY_MAP, "tiny"))
