"""Small maps and helpers shared by the agent tests."""

from __future__ import annotations

import pytest

from agent.gridworld import Task, TaskSpec, make_task

# 3 x 2, a wall between (0,0) and (0,1): small enough to enumerate all 4^6 policies.


@pytest.fixture
def loop_maze() -> Task:
    return make_task(TaskSpec())
