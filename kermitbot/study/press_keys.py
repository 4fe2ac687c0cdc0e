"""The two keys a trainer presses, chosen per experiment as *physical* keys
(``KeyboardEvent.code``): the study's ``/`` and ``z`` are the keys at the two ends of the bottom
row of a US keyboard, which on a German layout type ``-`` and ``y``. Matching the physical key
keeps the study's hand placement on every layout; the pages label each key with what the
participant's layout types (``navigator.keyboard.getLayoutMap()`` where the browser has it,
else the US label below)."""

from __future__ import annotations

import string
from dataclasses import dataclass
from typing import Any

from kermitbot.study.i18n import N_

US_LABELS: dict[str, str] = {
    **{f"Key{c}": c.lower() for c in string.ascii_uppercase},
    **{f"Digit{d}": d for d in string.digits},
    "Slash": "/",
    "Period": ".",
    "Comma": ",",
    "Semicolon": ";",
    "Quote": "'",
    "BracketLeft": "[",
    "BracketRight": "]",
    "Backslash": "\\",
    "Minus": "-",
    "Equal": "=",
    "Backquote": "`",
    "Space": "space",
}
"""The keys an experiment may choose (arrow keys drive the control period), with what each
types on a US layout."""

KEY_PLACES: dict[str, str] = {
    "Slash": N_("the key to the left of the right Shift key"),
    "KeyZ": N_("the first letter key of the bottom row"),
    "Space": N_("the space bar"),
}
"""Where a key is on every common layout (US, ISO and their national variants), for a page
that cannot ask the browser what the participant's layout types there."""


@dataclass(frozen=True)
class PressKeys:
    reward: str = "Slash"
    punish: str = "KeyZ"
    """``KeyboardEvent.code`` values; the defaults are the study's ``/`` and ``z``."""

    def __post_init__(self) -> None:
        for name, code in (("reward", self.reward), ("punish", self.punish)):
            if code not in US_LABELS:
                raise ValueError(f"the {name} key {code!r} is not one of {', '.join(US_LABELS)}")
        if self.reward == self.punish:
            raise ValueError("the reward and punish keys must be different keys")

    @property
    def reward_label(self) -> str:
        return US_LABELS[self.reward]

    @property
    def punish_label(self) -> str:
        return US_LABELS[self.punish]

    @property
    def reward_place(self) -> str | None:
        return KEY_PLACES.get(self.reward)

    @property
    def punish_place(self) -> str | None:
        return KEY_PLACES.get(self.punish)

    def to_dict(self) -> dict[str, str]:
        return {"reward": self.reward, "punish": self.punish}


def keys_of(settings: dict[str, Any]) -> PressKeys:
    """An experiment's keys (``Experiment.settings["feedback_keys"]``; the study's if unset)."""
    stored = settings.get("feedback_keys")
    return PressKeys(**stored) if stored else PressKeys()
