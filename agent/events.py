"""A run's events as plain data: what every driver feeds an engine, in order, and what a
replay reads back from the log. Times are the participant's (seconds)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class StepDue:
    """The wall (or virtual) clock says the next step is due; ``now`` is the latest
    participant time the driver has evidence for (``Learner.act``)."""

    now: float | None = None
    kind: str = "due"


@dataclass(frozen=True)
class Shown:
    """Step ``step`` was drawn at ``time``."""

    step: int
    time: float
    kind: str = "shown"


@dataclass(frozen=True)
class Press:
    """A credited key went down at ``time`` with reward ``value``."""

    seq: int
    value: float
    time: float
    step_on_screen: int
    kind: str = "press"


@dataclass(frozen=True)
class Paused:
    """The run stopped moving at ``time``: the page is hidden, gone, or not started. No step
    is due until it resumes; the step on screen stays there (and creditable) meanwhile."""

    time: float | None = None
    kind: str = "pause"


@dataclass(frozen=True)
class Resumed:
    """The run moves again; the step on screen gets its interval afresh from ``time``."""

    time: float | None = None
    kind: str = "resume"


@dataclass(frozen=True)
class RunEnded:
    """The run ended; its last step was on screen until ``time``."""

    time: float | None = None
    kind: str = "end"


EngineEvent = StepDue | Shown | Press | Paused | Resumed | RunEnded
