"""The channel to one participant's page: the socket when there is one, messages in order,
a backlog behind a send the socket could not take at once, "shown" acknowledgements riding on
the next message, and copies for admins watching the session.

"shown" reports are acknowledged in the ``acks`` field of the next message the participant is
sent (normally the next step), or by an ``ack`` of their own when none goes out within
``SHOWN_ACK_WAIT`` steps: one message less per step.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections import deque
from collections.abc import Awaitable, Callable
from typing import Any

import orjson
from fastapi import WebSocket

from app.live.protocol import server_message
from app.live.ticker import Ticker, start_eagerly

log = logging.getLogger(__name__)

WATCHED = ("hello", "step", "run_end")  # what an admin's live view is sent (and "press")
SHOWN_ACK_WAIT = 1.5
"""Step periods a "shown" acknowledgement waits for a message to ride on (the next step is
due within one)."""


class PageChannel:
    def __init__(
        self,
        participant_id: int,
        spawn: Callable[[Awaitable[Any]], asyncio.Task[Any]],
        ticker: Ticker,
        step_s: float,
    ) -> None:
        self.participant_id = participant_id  # for the log
        self.spawn = spawn
        self.ticker = ticker
        self.step_s = step_s
        self.ws: WebSocket | None = None
        self.watchers: set[asyncio.Queue[dict[str, Any]]] = set()
        self.shown_acks: list[dict[str, Any]] = []
        """Committed "shown" reports not yet acknowledged to the page."""
        self.acks_due = 0.0  # when the oldest of them must be acknowledged, at the latest
        self.ack_planned = False  # the ticker holds a deadline check for them
        self.backlog: tuple[WebSocket, deque[str], asyncio.Future[None]] | None = None
        """Messages waiting behind a send the socket could not take at once, in order."""

    def publish(self, message: dict[str, Any]) -> None:
        """Copy a message to every admin watching this session (read-only live view)."""
        for queue in self.watchers:
            if queue.qsize() < 1000:  # a stalled watcher never slows the participant
                queue.put_nowait(message)

    async def send(self, message: dict[str, Any]) -> None:
        """Send, and wait while the socket is not taking what it was sent (so that a page
        that stops reading holds up its own messages, never unboundedly)."""
        self.send_nowait(message)
        backlog = self.backlog
        if backlog is not None:
            await asyncio.wait((backlog[2],))

    def send_nowait(self, message: dict[str, Any]) -> None:
        """Send now, in order with everything sent before; a timed callback's way to send."""
        if message["type"] in WATCHED:
            self.publish(message)
        ws = self.ws
        if ws is None:
            return  # pending acknowledgements wait: the page resends its outbox on reconnect
        if self.shown_acks:
            message = {**message, "acks": self.shown_acks}
            self.shown_acks = []
        # orjson: cheaper than json.dumps, on the hottest path there is
        text = orjson.dumps(message).decode()
        backlog = self.backlog
        if backlog is not None and backlog[0] is ws:
            backlog[1].append(text)
            return
        try:
            rest = start_eagerly(ws.send_text(text))
        except Exception:  # the socket died under us: the receive loop will see it too
            log.debug("send failed for participant %s", self.participant_id)
            return
        if rest is not None:
            queue: deque[str] = deque()
            self.backlog = (ws, queue, self.spawn(self._drain(ws, queue, rest)))

    async def _drain(self, ws: WebSocket, queue: deque[str], first: asyncio.Task[None]) -> None:
        try:
            await first
            while queue:
                await ws.send_text(queue.popleft())
        except Exception:  # the socket died: what it missed, the page asks for on reconnect
            log.debug("send failed for participant %s", self.participant_id)
        finally:
            if self.backlog is not None and self.backlog[0] is ws:
                self.backlog = None

    def acknowledge_shown(self, phase: str, step: int) -> None:
        """Acknowledge a committed "shown" report with the next message sent, or on its own
        after ``SHOWN_ACK_WAIT`` step periods."""
        if not self.shown_acks:
            self.acks_due = time.monotonic() + SHOWN_ACK_WAIT * self.step_s
        self.shown_acks.append({"shown": step, "phase": phase})
        if not self.ack_planned:
            self.ack_planned = True
            self.ticker.call_at(self.acks_due, self._acknowledge_if_due, urgent=True)

    def _acknowledge_if_due(self, _: object) -> None:
        self.ack_planned = False
        if not self.shown_acks or self.ws is None:
            return  # carried by a message sent since, or kept for the page's reconnection
        if self.acks_due > time.monotonic() + self.ticker.slack_s:
            # acknowledgements made after the deadline checked for were carried
            self.ack_planned = True
            self.ticker.call_at(self.acks_due, self._acknowledge_if_due, urgent=True)
            return
        self.send_nowait(server_message("ack"))
