"""The one translation from logged rows to engine events, pauses included."""

from __future__ import annotations

from typing import Any

from agent.events import Paused, Press, Resumed, Shown, StepDue
from agent.replay import events_from_log


def step(index: int, ordinal: int, server_time: float) -> dict[str, Any]:
    return {
        "index": index,
        "ordinal": ordinal,
        "server_time": server_time,
        "participant_now": 100.0 + index,
        "shown_ordinal": ordinal + 1,
        "shown_time": 100.5 + index,
    }


def press(seq: int, ordinal: int, on_screen: int) -> dict[str, Any]:
    return {
        "seq": seq,
        "value": 1.0,
        "participant_time": 100.7 + on_screen,
        "step_on_screen": on_screen,
        "ordinal": ordinal,
    }


def pause(kind: str, server_time: float, t: float) -> dict[str, Any]:
    return {"kind": kind, "server_time": server_time, "participant_time": t}


def kinds(events: list[Any]) -> list[str]:
    return [f"{e.kind}{getattr(e, 'step', getattr(e, 'seq', ''))}" for e in events]


STEPS = [step(0, 0, 10.0), step(1, 2, 11.0), step(2, 5, 12.0), step(3, 7, 30.0)]
PRESSES = [press(1, 4, 1)]


def test_without_pauses_events_follow_their_ordinals() -> None:
    events = events_from_log(STEPS, PRESSES)
    assert kinds(events) == [
        "due", "shown0", "due", "shown1", "press1", "due", "shown2", "due", "shown3",
    ]  # fmt: skip
    assert events[4] == Press(1, 1.0, 101.7, 1)
    assert events[0] == StepDue(100.0) and events[1] == Shown(0, 100.5)


def test_a_pause_goes_after_the_last_step_chosen_before_it() -> None:
    pauses = [pause("pause", 12.4, 102.9), pause("resume", 29.5, 120.0)]
    events = events_from_log(STEPS, PRESSES, pauses)
    assert kinds(events) == [
        "due", "shown0", "due", "shown1", "press1", "due", "pause", "resume", "shown2", "due",
        "shown3",
    ]  # fmt: skip
    assert Paused(102.9) in events and Resumed(120.0) in events


def test_a_step_stamped_after_a_pause_it_preceded_stays_before_it() -> None:
    """An aVI-TAMER step is chosen, then planned; a pause during its planning is stamped
    before the step's row is. No step is chosen while paused: the step came first."""
    pauses = [pause("pause", 11.9, 102.0), pause("resume", 29.0, 119.0)]
    events = events_from_log(STEPS, PRESSES, pauses)
    assert kinds(events) == [
        "due", "shown0", "due", "shown1", "press1", "due", "pause", "resume", "shown2", "due",
        "shown3",
    ]  # fmt: skip
