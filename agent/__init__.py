"""Kermitbot's agent core: tasks, the TAMER reward model, credit assignment, planners.

Pure numpy: no web, no database, no clock, no global random state. The papers are cited by
short name (000 to 004, as in "002's Gamma delay"); ``docs/references.md`` names each one.
"""

from agent.config import DelayConfig, LearnerConfig
from agent.gridworld import ACTIONS, Task, TaskSpec, load_map, make_task
from agent.learner import Decision, Learner

__all__ = [
    "ACTIONS",
    "Decision",
    "DelayConfig",
    "Learner",
    "LearnerConfig",
    "Task",
    "TaskSpec",
    "load_map",
    "make_task",
]
