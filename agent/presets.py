"""The papers' experiments as data (the papers are named in docs/references.md).

Each preset names its conditions; a condition is a complete ``RunSpec`` plus the instruction
variant its trainers read. All conditions use the baseline agent unless stated.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Literal

from agent.behaviours import TargetBehaviour
from agent.config import LearnerConfig
from agent.engine import RunSpec, StopRule
from agent.gridworld import TaskSpec, make_task

GAMMAS = (0.0, 0.7, 0.9, 0.99, 1.0)


@dataclass(frozen=True)
class ConditionSpec:
    name: str
    run: RunSpec
    instruction_variant: str = "standard"  # "pit" adds: avoid the black pit

    @property
    def algorithm(self) -> str:
        return self.run.learner.algorithm

    def teaching(self, behaviour: TargetBehaviour) -> ConditionSpec:
        """This condition with a target behaviour for its trainers (``agent.behaviours``)."""
        return replace(
            self, run=replace(self.run, task=replace(self.run.task, behaviour=behaviour))
        )

    def on_map(self, name: str, text: str) -> ConditionSpec:
        """This condition on an experimenter's map (its text in the ``agent.gridworld``
        format; refused with ``MapFormatError`` or, if the condition has the pit and the map
        none, ``ValueError``)."""
        task = replace(self.run.task, map_name=name, map_text=text, blocked=())
        make_task(task)
        return replace(self, run=replace(self.run, task=task))


@dataclass(frozen=True)
class AnalysisWindow:
    """The part of a training run a preset's analysis reads, and its success threshold: a
    trainer succeeds fully with at least ``threshold`` episodes finished in the window."""

    threshold: int
    max_steps: int | None = None
    """The window ends before this step (``None``: the whole run)."""
    max_episodes: int | None = None
    """The window ends with this episode's goal."""
    ratio_trainers: Literal["successful", "goal-reaching"] = "successful"
    """Whose ratios the Spearman test against γ reads besides all trainers': fully
    successful ones (000) or those whose agent reached the goal at least once (001)."""
    also: tuple[AnalysisWindow, ...] = ()
    """Further windows with a Fisher Success test of their own (000 Figure 9 shows the
    local-bias experiment at 5 goals in 300 steps beside its own 10 in 450)."""

    def describe(self) -> str:
        if self.max_steps is None:
            return "the whole training run"
        return f"the first {self.max_episodes} episodes before step {self.max_steps + 1}"

    def success_test(self) -> str:
        """The name of this window's Fisher Success test."""
        if self.max_steps is None:
            return f"Fisher Success ({self.threshold})"
        return f"Fisher Success ({self.threshold} in the first {self.max_steps} steps)"

    def goals_within(self, goal_steps: Sequence[int]) -> int:
        """Episodes finished in the window, from the indices of a run's goal steps."""
        limit = math.inf if self.max_steps is None else self.max_steps
        finished = sum(1 for g in goal_steps if g < limit)
        return finished if self.max_episodes is None else min(finished, self.max_episodes)

    def end(self, goals: Sequence[bool]) -> int:
        """How many of a run's steps (``goals``: whether each reached the water) are in it."""
        return self.end_at([i for i, goal in enumerate(goals) if goal], len(goals))

    def end_at(self, goal_steps: Sequence[int], steps: int) -> int:
        """The same from the indices of the goal steps (ascending) and the run's length."""
        end = steps if self.max_steps is None else min(steps, self.max_steps)
        if self.max_episodes is not None and len(goal_steps) >= self.max_episodes:
            return min(end, int(goal_steps[self.max_episodes - 1]) + 1)
        return end

    def episodes_finished(self, goals: Sequence[bool]) -> int:
        return sum(bool(g) for g in goals[: self.end(goals)])


@dataclass(frozen=True)
class Preset:
    name: str
    title: str
    source: str
    conditions: tuple[ConditionSpec, ...]
    analysis: AnalysisWindow
    """What its analysis reads and calls success (the paper's own rule, in its source)."""


def gamma_label(gamma: float) -> str:
    return f"gamma-{gamma:g}"


def _condition(
    name: str,
    algorithm: str,
    gamma: float,
    episodic: bool,
    stop: StopRule,
    pit: bool = False,
    reward_model: str = "linear",
) -> ConditionSpec:
    return ConditionSpec(
        name=name,
        run=RunSpec(
            TaskSpec(episodic=episodic, pit=pit),
            LearnerConfig(
                algorithm=algorithm,  # type: ignore[arg-type]
                gamma=gamma,
                reward_model=reward_model,  # type: ignore[arg-type]
            ),
            stop,
        ),
        instruction_variant="pit" if pit else "standard",
    )


BIG_MAZE_RBF_WIDTH = 1 / 784
"""The authors' code's RBF width is in coordinates normalised to [0, 1]; on Loop-Maze (6 cells
a side) it gives an adjacent cell the activation e^-2. On the 15-cell big maze the same
activation needs width (1/14)² / 4."""


def _big_maze_condition(name: str, algorithm: str) -> ConditionSpec:
    """``big_maze`` (``agent/maps``): its shortest path is 34 moves, and 40 in-place sweeps
    a step do not make VI-TAMER's values converge (54 are needed from zero values with a
    uniform Ĥ: ``tests/agent/test_gridworld.py``), which 000's question about locally biased
    updates needs. Continuing, γ = 0.99; 5 goals or 600 steps (8 minutes)."""
    return ConditionSpec(
        name,
        RunSpec(
            TaskSpec(map_name="big_maze"),
            LearnerConfig(algorithm=algorithm, gamma=0.99, rbf_width=BIG_MAZE_RBF_WIDTH),  # type: ignore[arg-type]
            StopRule(max_steps=600, max_goals=5),
        ),
    )


FIVE_GOALS_300 = StopRule(max_steps=300, max_goals=5)
TEN_GOALS_450 = StopRule(max_steps=450, max_goals=10)
ALWAYS_450 = StopRule(max_steps=450, max_goals=None)

FIRST_FIVE_IN_300 = AnalysisWindow(threshold=5, max_steps=300, max_episodes=5)
"""000's stopping points for comparison with 001's episodic runs: 5 goals or 300 steps."""

PRESETS: dict[str, Preset] = {
    p.name: p
    for p in (
        Preset(
            "episodic-discount",
            "Discounting in the episodic task",
            "001 §V-B",
            tuple(_condition(gamma_label(g), "vi", g, True, FIVE_GOALS_300) for g in GAMMAS),
            AnalysisWindow(threshold=5, ratio_trainers="goal-reaching"),
        ),
        Preset(
            "continuing-task",
            "Discounting in the continuing task",
            "000 experiment 1",
            tuple(_condition(gamma_label(g), "vi", g, False, TEN_GOALS_450) for g in GAMMAS),
            # as 000 did, to compare with 001's episodic runs of 5 goals in 300 steps
            FIRST_FIVE_IN_300,
        ),
        Preset(
            "local-bias",
            "Locally biased (UCT) updates vs full sweeps",
            "000 experiment 2",
            (
                _condition("VI-cont", "vi", 0.99, False, TEN_GOALS_450),
                _condition("aVI-cont", "avi", 0.99, False, TEN_GOALS_450),
                _condition("aVI-epis", "avi", 0.99, True, TEN_GOALS_450),
            ),
            AnalysisWindow(threshold=10, also=(FIRST_FIVE_IN_300,)),
        ),
        Preset(
            "failure-state",
            "A failure pit",
            "000 experiment 3",
            (
                _condition("VI-cont", "vi", 0.99, False, ALWAYS_450, pit=True),
                _condition("VI-epis", "vi", 0.99, True, ALWAYS_450, pit=True),
                _condition("aVI-cont", "avi", 0.99, False, ALWAYS_450, pit=True),
                _condition("aVI-epis", "avi", 0.99, True, ALWAYS_450, pit=True),
            ),
            AnalysisWindow(threshold=10),
        ),
        Preset(
            "big-maze",
            "Local updates on a 15 × 15 maze",
            "new; 000's question",
            (
                _big_maze_condition("VI-cont", "vi"),
                _big_maze_condition("aVI-cont", "avi"),
            ),
            AnalysisWindow(threshold=5),
        ),
        Preset(
            "nexi-knn",
            "The Nexi robot's k-NN Ĥ on Loop-Maze",
            "new; 003's Algorithm 1",
            (
                _condition("kNN-TAMER", "vi", 0.0, False, TEN_GOALS_450, reward_model="knn"),
                _condition("linear-TAMER", "vi", 0.0, False, TEN_GOALS_450),
                _condition("kNN-VI-cont", "vi", 0.99, False, TEN_GOALS_450, reward_model="knn"),
            ),
            AnalysisWindow(threshold=10),
        ),
    )
}

PRACTICE_RUN = RunSpec(
    TaskSpec(map_name="practice", episodic=False),
    LearnerConfig(algorithm="vi", gamma=0.99),
    StopRule(max_steps=60, max_goals=None),
)
"""The practice session: the same for every condition, on the small practice map, so that
practice teaches the keys and the timing without hinting at the condition."""


def get_preset(name: str) -> Preset:
    if name not in PRESETS:
        raise KeyError(f"unknown preset {name!r}; presets: {', '.join(PRESETS)}")
    return PRESETS[name]
