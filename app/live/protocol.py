"""The websocket protocol: JSON messages validated with pydantic.

Documented in ``docs/protocol.md``. Client → server messages are parsed here; anything
malformed, oversized or out of phase gets an ``error`` reply and is recorded, and never ends
the run.
"""

from __future__ import annotations

import math
import time
from enum import IntEnum
from typing import Annotated, Any, Literal

import orjson
from pydantic import BaseModel, ConfigDict, Field, TypeAdapter, ValidationError, field_validator

from agent.engine import Engine, StepTaken
from agent.gridworld import ACTIONS, GridMap
from agent.timing import seconds_to_start_drawn

PROTOCOL_VERSION = 3
"""Sent in every server message; a client message that names another is from a page loaded
before the server changed, which is sent to reload (``OLD_PAGE``). 2: a press is ``press``.
3: a step's ``shown`` report is sent once its credit window has passed, with the page's
``clock``, in place of a ``clock`` report of its own (one message a step fewer)."""
OLD_PAGE = "old-page"

CLOCK_GUARD_S = 0.02
"""A page's clock report vouches for the time this long before it is sent: the browser
dispatches a key press a few milliseconds after it went down, so a press just before a report
may still be on its way into the page (``docs/protocol.md``, Timing). Sent in ``hello``."""


RESEND_PER_S = 20.0
"""A page sends reports again (its outbox) at most this many a second: a third of the server's
default rate limit, so that a long outage's backlog drains beside live presses, never into
the limit."""
RESEND_AFTER_S = 3.0
"""A report unacknowledged this long is sent again (a write that failed, a message dropped
by the rate limit): the page never waits for a reconnection to retry."""


class CloseCode(IntEnum):
    """The server's websocket close codes. The page reconnects after any other close, and
    after ``ELSEWHERE``; it stops after the others (``FINAL``)."""

    REPLACED = 4000  # the participant opened the study in another tab or window
    ABANDONED = 4001  # the page was away longer than the abandonment limit
    ELSEWHERE = 4003  # another server process drives the session
    NOT_LIVE = 4100  # the participant is not in a live stage: follow the redirect
    NOT_LOGGED_IN = 4401  # an admin's watch socket without a live admin session
    FORBIDDEN_ORIGIN = 4403  # the page is not of this server
    UNKNOWN_PARTICIPANT = 4404
    TRY_AGAIN = 1013  # the database is away for a moment (WebSocket's own "try again later")


FINAL_CLOSE_CODES = (
    CloseCode.REPLACED,
    CloseCode.ABANDONED,
    CloseCode.NOT_LIVE,
    CloseCode.FORBIDDEN_ORIGIN,
    CloseCode.UNKNOWN_PARTICIPANT,
)


def page_constants() -> dict[str, Any]:
    """What the browser client takes from this module (rendered into the task page and the
    admin's watch page, so the pages and the server share one definition)."""
    return {
        "version": PROTOCOL_VERSION,
        "close_codes": {code.name.lower(): int(code) for code in CloseCode},
        "final_close_codes": [int(code) for code in FINAL_CLOSE_CODES],
        "resend_per_s": RESEND_PER_S,
        "resend_after_ms": 1000 * RESEND_AFTER_S,
    }


class _Message(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True)


def _finite(value: float) -> float:
    if not math.isfinite(value):
        raise ValueError("must be a finite number")
    return value


def _finite_or_none(value: float | None) -> float | None:
    return None if value is None else _finite(value)


class Ready(_Message):
    """The page is drawn and the participant pressed Start (or came back)."""

    type: Literal["ready"]


Phase = Literal["control", "practice", "training"]
"""A run's phase: one of ``app.flow.LIVE_STAGES`` (a test holds them equal)."""


class ShownMsg(_Message):
    """The frame that drew step ``step`` was shown at participant time ``t`` (seconds); sent
    once the step's credit window has passed, with ``clock`` as a ``ClockMsg``'s ``t``."""

    type: Literal["shown"]
    step: int = Field(ge=0)
    t: float
    clock: float | None = None
    """The page has sent every key press that went down before this participant time."""
    phase: Phase | None = None
    """The phase the step belongs to (a report can arrive after the next phase began)."""

    _t = field_validator("t", "clock")(_finite_or_none)


class PressMsg(_Message):
    """A key went down: ``value`` +1 (the reward key) or −1 (the punish key), at participant
    time ``t``."""

    type: Literal["press"]
    seq: int = Field(ge=0, le=10_000_000)
    value: Literal[1, -1]
    key: str = Field(max_length=16, pattern=r"^[^\x00-\x1f\x7f]*$")
    """The browser's ``event.key``: printable (a NUL could not even be stored in PostgreSQL)."""
    code: str | None = Field(default=None, max_length=32, pattern=r"^[A-Za-z0-9]*$")
    """The browser's ``event.code``, the physical key (``kermitbot.study.press_keys``)."""
    t: float
    step: int = Field(ge=-1)
    repeat: bool = False
    phase: Phase | None = None

    _t = field_validator("t")(_finite)


class ClockMsg(_Message):
    """The page's word that it has sent every key press that went down before participant
    time ``t``: the evidence on which a step's credit window is closed."""

    type: Literal["clock"]
    t: float
    phase: Phase | None = None

    _t = field_validator("t")(_finite)


class StoppedMsg(_Message):
    """Answer to ``stop``: the page stopped taking presses for ``phase`` and drew the run's end
    at participant time ``t``; the run's last step was on screen until then."""

    type: Literal["stopped"]
    t: float
    phase: Phase | None = None

    _t = field_validator("t")(_finite)


class MoveMsg(_Message):
    """Control period: the participant pressed an arrow key."""

    type: Literal["move"]
    action: Literal["up", "down", "left", "right"]


class PingMsg(_Message):
    type: Literal["ping"]
    id: int
    t: float
    rtt_ms: float | None = Field(default=None, ge=0, le=600_000)
    """The round-trip time the client measured with the previous ping, for the monitor."""

    _t = field_validator("t")(_finite)


class VisibilityMsg(_Message):
    type: Literal["visibility"]
    hidden: bool
    t: float

    _t = field_validator("t")(_finite)


class FocusMsg(_Message):
    """The page lost keyboard focus (a find bar, another window in front, a click outside
    it) or got it back, at participant time ``t``: practice and training pause without it."""

    type: Literal["focus"]
    focused: bool
    t: float
    phase: Phase | None = None

    _t = field_validator("t")(_finite)


_PRINTABLE = r"^[^\x00-\x1f\x7f]*$"


class OtherKeyMsg(_Message):
    """A key that is neither the reward nor the punish key went down while the run took
    presses (the page answered it; nothing is credited)."""

    type: Literal["other_key"]
    key: str = Field(max_length=16, pattern=_PRINTABLE)
    code: str | None = Field(default=None, max_length=32, pattern=r"^[A-Za-z0-9]*$")
    t: float
    phase: Phase | None = None

    _t = field_validator("t")(_finite)


class DisplayMsg(_Message):
    """The participant's browser and display, measured by the page during a run: its frame
    period (the median interval between animation frames), the user agent, the device pixel
    ratio, and the window's and screen's sizes in CSS pixels."""

    type: Literal["display"]
    frame_period_ms: float = Field(gt=0, le=1000)
    frames: int = Field(ge=0, le=10_000_000)
    """How many frame intervals the period is the median of."""
    user_agent: str = Field(max_length=512, pattern=_PRINTABLE)
    device_pixel_ratio: float = Field(gt=0, le=16)
    window_width: int = Field(ge=0, le=100_000)
    window_height: int = Field(ge=0, le=100_000)
    screen_width: int = Field(ge=0, le=100_000)
    screen_height: int = Field(ge=0, le=100_000)
    phase: Phase | None = None

    _period = field_validator("frame_period_ms", "device_pixel_ratio")(_finite)


ClientMessage = Annotated[
    Ready
    | ShownMsg
    | PressMsg
    | ClockMsg
    | StoppedMsg
    | MoveMsg
    | PingMsg
    | VisibilityMsg
    | FocusMsg
    | OtherKeyMsg
    | DisplayMsg,
    Field(discriminator="type"),
]
_client_adapter: TypeAdapter[ClientMessage] = TypeAdapter(ClientMessage)


class ProtocolError(Exception):
    def __init__(self, code: str, message: str) -> None:
        super().__init__(message)
        self.code = code
        self.message = message


def parse_client_message(raw: str | bytes, max_bytes: int) -> ClientMessage:
    if len(raw) > max_bytes:
        raise ProtocolError("too-large", f"messages are limited to {max_bytes} bytes")
    try:
        data = orjson.loads(raw)
    except (ValueError, UnicodeDecodeError) as error:
        raise ProtocolError("bad-json", f"not JSON: {error}") from error
    if not isinstance(data, dict):
        raise ProtocolError("bad-message", "a message is a JSON object with a 'type'")
    version = data.pop("v", PROTOCOL_VERSION)
    if version != PROTOCOL_VERSION:
        raise ProtocolError(
            OLD_PAGE, f"the page speaks protocol {version!r}, this server {PROTOCOL_VERSION}"
        )
    try:
        return _client_adapter.validate_python(data)
    except ValidationError as error:
        details = "; ".join(
            f"{'.'.join(str(p) for p in e['loc'])}: {e['msg']}" for e in error.errors()[:3]
        )
        raise ProtocolError("invalid", details) from error


def server_message(kind: str, **fields: Any) -> dict[str, Any]:
    return {"v": PROTOCOL_VERSION, "type": kind, **fields}


def server_error_message() -> dict[str, Any]:
    """Something failed on the server, not because of what the page sent (logged)."""
    return server_message("error", code="server", message="a server error occurred")


def saving_message() -> dict[str, Any]:
    """The database has not taken what the page sent, or the next step, yet: the page shows
    "Saving…" until its next step, and sends again what was not acknowledged."""
    return server_message("error", code="saving", message="saving is slow; please wait")


def grid_description(grid: GridMap, pit: bool) -> dict[str, Any]:
    return {
        "name": grid.name,
        "width": grid.width,
        "height": grid.height,
        "open": sorted([list(c) for c in grid.open_cells]),
        "walls": sorted(sorted([list(a), list(b)]) for a, b in (tuple(w) for w in grid.walls)),
        "start": list(grid.start),
        "goal": list(grid.goal),
        "pit": list(grid.pit) if pit and grid.pit else None,
    }


def step_message(step: StepTaken, phase: str, step_s: float, pause_s: float) -> dict[str, Any]:
    """A move as the page draws it. After a move into the water or the pit the page draws the
    robot at the start ``start_drawn_after_ms`` later, as the study's loop did
    (``agent.timing``)."""
    reached_end = step.goal or step.pit
    return server_message(
        "step",
        phase=phase,
        step=step.step,
        prev=list(step.cell),
        cell=list(step.next_cell),
        action=ACTIONS[step.action],
        episode=step.episode,
        goal=step.goal,
        pit=step.pit,
        goals=step.goals,
        steps_left=step.steps_left,
        start_drawn_after_ms=(
            round(1000 * seconds_to_start_drawn(step_s, pause_s)) if reached_end else None
        ),
        server_time=time.time(),
    )


def hello_message(
    phase: str,
    engine: Engine,
    last_step: dict[str, Any] | None,
    *,
    step_ms: float,
    episode_end_pause_ms: float,
    started: bool,
    next_seq: int,
) -> dict[str, Any]:
    """What a page is told when it connects to a run (``docs/protocol.md``)."""
    window = engine.credit_window_s
    return server_message(
        "hello",
        phase=phase,
        map=grid_description(engine.task.grid, engine.task.pit is not None),
        position=list(engine.task.cells[engine.position]),
        last_step=last_step,
        goals=engine.goals,
        goals_needed=engine.goals_needed,
        steps_left=engine.steps_left,
        step_ms=step_ms,
        episode_end_pause_ms=episode_end_pause_ms,
        credit_window_ms=None if window is None else 1000 * window,
        clock_guard_ms=1000 * CLOCK_GUARD_S,
        started=started,
        next_seq=next_seq,
    )
