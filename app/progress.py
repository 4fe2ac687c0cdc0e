"""The participant's journey as the pages show it: which part they are in, of how many, and
about how long is left (the consent page promises a duration; the bar keeps the promise
visible)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from app.flow import STAGES
from kermitbot.study.i18n import N_

PARTS: dict[str, str] = {
    "consent": N_("Consent"),
    "instructions": N_("Instructions"),
    "control": N_("Driving practice"),
    "practice": N_("Practice training"),
    "training": N_("Training"),
    "survey": N_("Survey"),
}
"""The parts a participant passes through, by stage, in the order of ``app.flow.STAGES``."""

FIXED_MINUTES = {"consent": 1.0, "instructions": 2.0, "control": 1.5, "survey": 2.0}
"""About how long the parts take whose length is not set by the step period."""


@dataclass(frozen=True)
class Part:
    stage: str
    name: str
    minutes_left: int
    """About how long is left from this part's start, rounded up."""


@dataclass(frozen=True)
class Progress:
    parts: tuple[Part, ...]
    current: int
    """0-based index of the participant's part."""

    @property
    def here(self) -> Part:
        return self.parts[self.current]


def minutes_of(stage: str, step_s: float, practice_steps: int, training_steps: int) -> float:
    if stage == "practice":
        return practice_steps * step_s / 60 + 0.5  # and reading the overlay
    if stage == "training":
        return training_steps * step_s / 60 + 0.5
    return FIXED_MINUTES[stage]


def progress(stage: str, step_s: float, practice_steps: int, training_steps: int) -> Progress:
    """Where ``stage`` is in the journey; ``training_steps`` is the longest run a condition
    allows (the training is at most that long)."""
    order = [s for s in STAGES if s in PARTS]
    minutes = [minutes_of(s, step_s, practice_steps, training_steps) for s in order]
    parts = tuple(
        Part(s, PARTS[s], max(1, math.ceil(sum(minutes[i:])))) for i, s in enumerate(order)
    )
    return Progress(parts, order.index(stage))
