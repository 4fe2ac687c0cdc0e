"""What a participant's page reported about itself during training: how often and how long it
was without keyboard focus, the keys pressed that were neither trainer key, and its browser
and display (``docs/protocol.md``: the ``focus``, ``other_key`` and ``display`` messages)."""

from __future__ import annotations

import json
import re
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

from analysis.data import Row

# the engine's own token comes last in a user agent that names several (Edge names Chrome
# and Safari too, Chrome names Safari), so the more specific names are tried first
_BROWSERS = (
    ("Edge", r"\bEdg(e|A|iOS)?/"),
    ("Opera", r"\bOPR/"),
    ("Firefox", r"\bFirefox/"),
    ("Chrome", r"\b(Chrome|Chromium|CriOS)/"),
    ("Safari", r"\bVersion/[\d.]+.*\bSafari/"),
    ("WebKit", r"\bAppleWebKit/"),
)


def browser_family(user_agent: str | None) -> str | None:
    """The browser a user agent names: Edge, Opera, Firefox, Chrome, Safari, or WebKit for
    another WebKit browser (Linux's WebKitGTK); None if unknown."""
    if not user_agent:
        return None
    return next((name for name, pattern in _BROWSERS if re.search(pattern, user_agent)), None)


@dataclass
class PageReport:
    focus_losses: int = 0
    unfocused_s: float = 0.0
    """Participant time from each loss of focus to its return (or the run's end)."""
    other_keys: int = 0
    display: dict[str, Any] | None = None

    @property
    def browser(self) -> str | None:
        return browser_family(self.display["user_agent"]) if self.display else None

    @property
    def frame_period_ms(self) -> float | None:
        return float(self.display["frame_period_ms"]) if self.display else None


def _detail(event: Row) -> dict[str, Any]:
    detail = event.get("detail") or {}
    return json.loads(detail) if isinstance(detail, str) else dict(detail)


def page_report(events: Iterable[Row], run: Row, fallback_run_id: int | None = None) -> PageReport:
    """The report of the training run ``run`` from its participant's session events (in the
    order they were recorded); the display of ``fallback_run_id`` (practice) if training
    stored none."""
    report = PageReport()
    lost_at: float | None = None
    fallback: dict[str, Any] | None = None
    for event in events:
        kind, t = event["kind"], event.get("participant_time")
        if event.get("run_id") == fallback_run_id and kind == "display":
            fallback = _detail(event)
        if event.get("run_id") != run["id"]:
            continue
        if kind == "focus-lost" and lost_at is None:
            report.focus_losses += 1
            lost_at = t
        elif kind == "focus-back" and lost_at is not None:
            if t is not None:
                report.unfocused_s += max(0.0, t - lost_at)
            lost_at = None
        elif kind == "other-key":
            report.other_keys += 1
        elif kind == "display":
            report.display = _detail(event)
    end = run.get("end_participant_time")
    if lost_at is not None and end is not None:
        report.unfocused_s += max(0.0, end - lost_at)
    if report.display is None:
        report.display = fallback
    return report


def unfocused_limit(settings: dict[str, Any] | str | None) -> float | None:
    """The experiment's exclusion of pages without keyboard focus: seconds of training
    without it beyond which a participant is excluded (``None``: no such exclusion). An
    export's settings are JSON text."""
    if isinstance(settings, str):
        settings = json.loads(settings) if settings else None
    value = (settings or {}).get("exclude_unfocused_s")
    return None if value is None else float(value)
