"""The study's clock: the step period, and what reaching the water or the pit costs in time.

In the authors' study loop (``RunLocalExperiment`` driving ``TinyGlueExtended`` in
agent-then-environment order, one tick every ``stepDurInMilliSecs`` = 800 ms), a move into
the water (or the pit) is drawn at its tick; the next tick only ends the episode
(``agent_end``), after which the loop sleeps ``PAUSE_DUR_AFTER_EP`` = 1,000 ms and restarts
its timer; the first tick after the pause starts the environment (the robot is drawn at the
start) and the one after it is the agent's first move. The agent's step that reached the
water is not closed until that first move (``agent_end`` records no end of the time step;
``agent_start`` does), so it is on screen 2·0.8 + 1.0 = 2.6 s, of which the first 1.8 s
show the robot at the water and the last 0.8 s at the start. Presses during part of that
time were lost in the code (``agent.credit``, ``EpisodeEndLoss``): the ``agent_end`` tick
divides it, one step period after the move.

The live driver, the simulation and the bots take their timing from here, and the learner
its clock (``StudyClock``): where the code did something by elapsed time (value iteration's
sweeps, the ``agent_end`` tick), the learner counts it from this schedule, never a clock.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

STEP_S = 0.8
"""The agent takes one step every 0.8 s (000, 001; the code's stepDurInMilliSecs)."""
EPISODE_END_PAUSE_S = 1.0
"""The pause after an episode ends (the code's RunLocalExperiment.PAUSE_DUR_AFTER_EP)."""


@dataclass(frozen=True)
class StudyClock:
    """The schedule a run is driven at: its step period and the pause after the water."""

    step_s: float = STEP_S
    episode_end_pause_s: float = EPISODE_END_PAUSE_S

    def __post_init__(self) -> None:
        if not (self.step_s > 0 and self.episode_end_pause_s >= 0):
            raise ValueError("the step period must be positive and the pause >= 0")

    def seconds_to_next_step(self, reached_end: bool) -> float:
        return seconds_to_next_step(reached_end, self.step_s, self.episode_end_pause_s)

    def to_dict(self) -> dict[str, float]:
        """As a run's ``run_spec["timing"]`` records it."""
        return {"step_s": self.step_s, "episode_end_pause_s": self.episode_end_pause_s}

    @classmethod
    def of(cls, run_spec: dict[str, Any]) -> StudyClock:
        """The clock a run says it was driven at; the study's for one that does not say (a
        condition's own spec, or a run recorded before runs recorded it)."""
        timing = run_spec.get("timing")
        if not isinstance(timing, dict):
            return cls()
        return cls(float(timing["step_s"]), float(timing["episode_end_pause_s"]))


def seconds_to_next_step(
    reached_end: bool, step_s: float = STEP_S, pause_s: float = EPISODE_END_PAUSE_S
) -> float:
    """From a step being shown to the next: one period, or, after a move into the water or
    the pit, the episode's end tick, the pause and the start tick before the next move."""
    return 2 * step_s + pause_s if reached_end else step_s


def seconds_to_start_drawn(step_s: float = STEP_S, pause_s: float = EPISODE_END_PAUSE_S) -> float:
    """From a move into the water or the pit being shown to the robot drawn at the start."""
    return step_s + pause_s
