"""The study's clock: the step period, and what reaching the water or the pit costs in time.

In the authors' study loop (``RunLocalExperiment`` driving ``TinyGlueExtended`` in
agent-then-environment order, one tick every ``stepDurInMilliSecs`` = 800 ms), a move into
the water (or the pit) is drawn at its tick; the next tick only ends the episode
(``agent_end``), after which the loop sleeps ``PAUSE_DUR_AFTER_EP`` = 1,000 ms and restarts
its timer; the first tick after the pause starts the environment (the robot is drawn at the
start) and the one after it is the agent's first move. The agent's step that reached the
water is not closed until that first move (``agent_end`` records no end of the time step;
``agent_start`` does), so it stays creditable throughout: 2·0.8 + 1.0 = 2.6 s, of which the
first 1.8 s show the robot at the water and the last 0.8 s at the start.

The live driver, the simulation and the bots all take their timing from here; replays need
none (events carry their own times).
"""

from __future__ import annotations

STEP_S = 0.8
"""The agent takes one step every 0.8 s (000, 001; the code's stepDurInMilliSecs)."""
EPISODE_END_PAUSE_S = 1.0
"""The pause after an episode ends (the code's RunLocalExperiment.PAUSE_DUR_AFTER_EP)."""


def timing_record(step_s: float = STEP_S, pause_s: float = EPISODE_END_PAUSE_S) -> dict[str, float]:
    """The timing a run was driven at, as its ``run_spec`` records it."""
    return {"step_s": step_s, "episode_end_pause_s": pause_s}


def timing_of(run_spec: dict[str, object]) -> tuple[float, float]:
    """(step period, pause after the water) a run was driven at; the study's for a run that
    does not say (recorded before runs recorded it, or a condition's own spec)."""
    timing = run_spec.get("timing")
    if not isinstance(timing, dict):
        return STEP_S, EPISODE_END_PAUSE_S
    return float(timing["step_s"]), float(timing["episode_end_pause_s"])


def seconds_to_next_step(
    reached_end: bool, step_s: float = STEP_S, pause_s: float = EPISODE_END_PAUSE_S
) -> float:
    """From a step being shown to the next: one period, or, after a move into the water or
    the pit, the episode's end tick, the pause and the start tick before the next move."""
    return 2 * step_s + pause_s if reached_end else step_s


def seconds_to_start_drawn(step_s: float = STEP_S, pause_s: float = EPISODE_END_PAUSE_S) -> float:
    """From a move into the water or the pit being shown to the robot drawn at the start."""
    return step_s + pause_s
