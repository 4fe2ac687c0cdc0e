"""The participant's side of the websocket protocol (``docs/protocol.md``), in Python: the
messages a page sends, and what a client must keep of what the server says. The bots, the
load generator and the tests' clients speak through it, over whichever socket they hold; the
close codes and the version are the server's own (``app.live.protocol``), as the browser's are.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

from agent.gridworld import GridMap, Task, TaskSpec, make_task
from app.live.protocol import (
    FINAL_CLOSE_CODES,
    PROTOCOL_VERSION,
    RESEND_AFTER_S,
    RESEND_PER_S,
    CloseCode,
)
from kermitbot.study.press_keys import PressKeys

__all__ = [
    "FINAL_CLOSE_CODES",
    "RESEND_AFTER_S",
    "RESEND_PER_S",
    "CloseCode",
    "Inbox",
    "Outbox",
    "clock",
    "display",
    "focus",
    "move",
    "other_key",
    "ping",
    "press",
    "ready",
    "reconnects_after",
    "shown",
    "shown_report_at",
    "stopped",
    "visibility",
]

Message = dict[str, Any]


def _message(kind: str, **fields: Any) -> Message:
    return {"v": PROTOCOL_VERSION, "type": kind, **fields}


def ready() -> Message:
    return _message("ready")


def move(action: str) -> Message:
    return _message("move", action=action)


def shown(step: int, t: float, phase: str, clock: float | None = None) -> Message:
    """Step ``step`` was drawn at ``t``; ``clock``: every press before it has been sent."""
    if clock is None:
        return _message("shown", step=step, t=t, phase=phase)
    return _message("shown", step=step, t=t, clock=clock, phase=phase)


def shown_report_at(drawn_at: float, credit_window_s: float, clock_guard_s: float) -> float:
    """When a page sends the ``shown`` report of a step drawn at ``drawn_at``: once the step's
    credit window has passed, so that the report's clock (its send time less the guard)
    vouches for the window's end."""
    return drawn_at + credit_window_s + clock_guard_s


def press(
    seq: int, value: int, t: float, step: int, phase: str, *, repeat: bool = False
) -> Message:
    keys = PressKeys()  # the study's, as a US keyboard types them
    key, code = (keys.reward_label, keys.reward) if value > 0 else (keys.punish_label, keys.punish)
    return _message(
        "press",
        seq=seq,
        value=value,
        key=key,
        code=code,
        t=t,
        step=step,
        phase=phase,
        repeat=repeat,
    )


def clock(t: float, phase: str) -> Message:
    return _message("clock", t=t, phase=phase)


def stopped(t: float, phase: str) -> Message:
    return _message("stopped", t=t, phase=phase)


def ping(number: int, t: float, rtt_ms: float | None = None) -> Message:
    return _message("ping", id=number, t=t, rtt_ms=rtt_ms)


def visibility(hidden: bool, t: float) -> Message:
    return _message("visibility", hidden=hidden, t=t)


def focus(focused: bool, t: float, phase: str) -> Message:
    return _message("focus", focused=focused, t=t, phase=phase)


def other_key(key: str, code: str | None, t: float, phase: str) -> Message:
    return _message("other_key", key=key, code=code, t=t, phase=phase)


def display(frame_period_ms: float, frames: int, phase: str, **browser: Any) -> Message:
    """A page's display report; ``browser``: its user_agent, device_pixel_ratio and window and
    screen sizes (a desktop browser's by default)."""
    measured = {
        "user_agent": "Mozilla/5.0 (X11; Linux x86_64) kermitbot-client",
        "device_pixel_ratio": 1.0,
        "window_width": 1366,
        "window_height": 768,
        "screen_width": 1920,
        "screen_height": 1080,
        **browser,
    }
    return _message(
        "display", frame_period_ms=frame_period_ms, frames=frames, phase=phase, **measured
    )


def reconnects_after(close_code: int | None) -> bool:
    """Whether a page reconnects after the server closed with ``close_code``."""
    return close_code not in FINAL_CLOSE_CODES


@dataclass
class Inbox:
    """What the server has said that a client must keep: which presses and "shown" reports
    are acknowledged (by an ``ack``, or riding on any message's ``acks``), the errors, and
    the requests to stop."""

    acked: set[int] = field(default_factory=set)
    """Presses (``seq``) the server has committed."""
    shown_acked: set[tuple[str, int]] = field(default_factory=set)
    """(phase, step) of "shown" reports the server has committed."""
    errors: list[Message] = field(default_factory=list)
    stops: list[Message] = field(default_factory=list)

    def take(self, message: Message) -> Message:
        kind = message["type"]
        if kind == "ack" and "seq" in message:  # an ack may carry only "shown" acks
            self.acked.add(message["seq"])
        for ack in message.get("acks", ()):
            self.shown_acked.add((ack["phase"], ack["shown"]))
        if kind == "error":
            self.errors.append(message)
        elif kind == "stop":
            self.stops.append(message)
        return message


def outbox_key(message: Message) -> str:
    """Which report a message is, as the page's outbox keys it: a report sent again (after
    a reconnection) replaces its earlier copy."""
    kind = message["type"]
    if kind == "press":
        return f"press:{message['seq']}"
    if kind == "shown":
        return f"shown:{message['phase']}:{message['step']}"
    if kind == "stopped":
        return f"stopped:{message['phase']}"
    raise ValueError(f"{kind!r} messages are not kept until acknowledged")


@dataclass
class Outbox:
    """The reports a page keeps until the server acknowledges them, and sends again after
    reconnecting (``static/js/connection.js``): presses, "shown" reports, and the answer to
    ``stop`` (kept until the run ends)."""

    acknowledged: set[str] = field(default_factory=set)
    """The keys of every report the server acknowledged."""
    waiting: dict[str, Message] = field(default_factory=dict)
    sent_at: dict[str, float] = field(default_factory=dict)
    """When each waiting report was last sent (``time.monotonic``)."""

    def put(self, message: Message) -> Message:
        key = outbox_key(message)
        self.waiting[key] = message
        self.sent_at[key] = time.monotonic()
        return message

    def overdue(self, now: float, after_s: float = RESEND_AFTER_S) -> list[Message]:
        """The reports sent at least ``after_s`` ago and still not acknowledged, as sent
        again now (the page resends them so, without waiting for a reconnection: a report
        the database could not take is answered "saving", never acknowledged)."""
        due = [k for k in self.waiting if now - self.sent_at.get(k, now) >= after_s]
        for key in due:
            self.sent_at[key] = now
        return [self.waiting[k] for k in due]

    def get(self, key: str) -> Message | None:
        return self.waiting.get(key)

    def take(self, message: Message) -> None:
        """Drop what a server message acknowledges (its ``seq``, or the "shown" reports in
        its ``acks``)."""
        keys = [f"shown:{a.get('phase')}:{a.get('shown')}" for a in message.get("acks", ())]
        if message["type"] == "ack" and "seq" in message:
            keys.append(f"press:{message['seq']}")
        for key in keys:
            if self.waiting.pop(key, None) is not None:
                self.sent_at.pop(key, None)
                self.acknowledged.add(key)

    def run_ended(self, phase: str) -> None:
        self.waiting.pop(f"stopped:{phase}", None)
        self.sent_at.pop(f"stopped:{phase}", None)

    def waiting_keys(self) -> list[str]:
        """The waiting reports' keys, in the order they were first sent."""
        return list(self.waiting)

    def __iter__(self) -> Iterator[Message]:
        return iter(list(self.waiting.values()))

    def __len__(self) -> int:
        return len(self.waiting)


def task_shown(shown: dict[str, Any]) -> Task:
    """The task of the map a hello shows (``app.live.protocol.grid_description``): a shipped map
    or an experimenter's own, which a client knows only from what it is shown."""
    grid = GridMap(
        name=shown["name"],
        width=shown["width"],
        height=shown["height"],
        open_cells=frozenset((x, y) for x, y in shown["open"]),
        walls=frozenset(frozenset(((a[0], a[1]), (b[0], b[1]))) for a, b in shown["walls"]),
        start=(shown["start"][0], shown["start"][1]),
        goal=(shown["goal"][0], shown["goal"][1]),
        pit=(shown["pit"][0], shown["pit"][1]) if shown["pit"] else None,
    )
    return make_task(TaskSpec(map_name=grid.name, pit=grid.pit is not None), grid)
