"""Sending to a page: at once and in order, and a page that stops reading holds up only its
own messages (never another participant's, never the server's timed work)."""

from __future__ import annotations

import asyncio
from typing import Any, cast

import orjson
from fastapi import WebSocket

from app.live.manager import SessionManager
from app.live.participant import LiveParticipant
from app.live.recorder import Recorder
from tests.app.settings_for_tests import make_settings


class Page:
    """A websocket whose sends wait while ``reading`` is clear, as a socket whose peer stops
    reading makes uvicorn's send wait for the transport to drain."""

    def __init__(self) -> None:
        self.reading = asyncio.Event()
        self.reading.set()
        self.received: list[dict[str, Any]] = []

    async def send_text(self, text: str) -> None:
        await self.reading.wait()
        self.received.append(orjson.loads(text))

    def kinds(self) -> list[str]:
        return [m["type"] for m in self.received]


def session_on(manager: SessionManager, pid: int, page: Page) -> LiveParticipant:
    session = LiveParticipant(manager, pid, f"token-{pid}")
    session.channel.ws = cast(WebSocket, page)
    return session


def manager() -> SessionManager:
    return SessionManager(make_settings("sqlite://"), cast(Recorder, None))


def test_a_send_to_a_reading_page_is_done_at_once() -> None:
    async def main() -> None:
        page = Page()
        session = session_on(manager(), 1, page)
        session.channel.send_nowait({"type": "pong", "id": 1})
        assert page.kinds() == ["pong"]  # no task, no turn of the event loop
        assert session.channel.backlog is None

    asyncio.run(main())


def test_a_page_that_stops_reading_holds_up_only_its_own_messages_in_order() -> None:
    async def main() -> None:
        owner = manager()
        stalled, other = Page(), Page()
        slow, fine = session_on(owner, 1, stalled), session_on(owner, 2, other)
        stalled.reading.clear()
        for n in range(3):
            slow.channel.send_nowait({"type": "step", "step": n})
            fine.channel.send_nowait({"type": "step", "step": n})
        assert [m["step"] for m in other.received] == [0, 1, 2]
        assert stalled.received == [] and slow.channel.backlog is not None
        replying = asyncio.ensure_future(slow.channel.send({"type": "ack", "seq": 7}))
        await asyncio.sleep(0.02)
        assert not replying.done()  # the receive loop waits with its page, no further
        stalled.reading.set()
        await asyncio.wait_for(replying, 1)
        assert [m.get("step", m.get("seq")) for m in stalled.received] == [0, 1, 2, 7]
        await asyncio.sleep(0)
        assert slow.channel.backlog is None  # drained: the next send is immediate again
        slow.channel.send_nowait({"type": "step", "step": 3})
        assert stalled.received[-1]["step"] == 3

    asyncio.run(main())


def test_a_new_socket_does_not_wait_behind_the_old_ones_backlog() -> None:
    async def main() -> None:
        owner = manager()
        old, new = Page(), Page()
        session = session_on(owner, 1, old)
        old.reading.clear()
        session.channel.send_nowait({"type": "step", "step": 0})
        session.channel.ws = cast(WebSocket, new)  # the participant reconnected
        session.channel.send_nowait({"type": "hello"})
        assert new.kinds() == ["hello"]

    asyncio.run(main())


def test_shown_acknowledgements_ride_on_the_next_message() -> None:
    async def main() -> None:
        page = Page()
        session = session_on(manager(), 1, page)
        session.channel.acknowledge_shown("training", 4)
        session.channel.acknowledge_shown("training", 5)
        session.channel.send_nowait({"type": "step", "step": 6})
        assert page.received[0]["acks"] == [
            {"shown": 4, "phase": "training"},
            {"shown": 5, "phase": "training"},
        ]
        session.channel.send_nowait({"type": "step", "step": 7})
        assert "acks" not in page.received[1]

    asyncio.run(main())


def test_an_acknowledgement_with_nothing_to_ride_on_goes_alone_after_the_wait() -> None:
    async def main() -> None:
        owner = manager()  # steps of 10 ms: the wait is 15 ms
        quiet, busy = Page(), Page()
        alone, carried = session_on(owner, 1, quiet), session_on(owner, 2, busy)
        alone.channel.acknowledge_shown("training", 1)
        carried.channel.acknowledge_shown("training", 1)
        carried.channel.send_nowait({"type": "step", "step": 2})
        await asyncio.sleep(0.005)
        assert quiet.received == []  # not before the wait is over
        await asyncio.sleep(0.05)
        assert quiet.kinds() == ["ack"] and quiet.received[0]["acks"][0]["shown"] == 1
        assert busy.kinds() == ["step"]  # carried: no acknowledgement of its own

    asyncio.run(main())
