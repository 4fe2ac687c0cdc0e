"""After a stalled connection, nothing the page sends that vouches for a time overtakes the
presses it is resending, in a real Chromium against a real server: the server finishes a
step's credit window on the page's word that every press before a time has been sent, so a
clock that went ahead of older presses still queued for resending would make them late and
lose their credit (docs/protocol.md, Timing)."""

from __future__ import annotations

import json
import re
from typing import Any

import pytest
from sqlalchemy import select

from kermitbot.harness.browser import begin_practice_training, launch, wait_until, watched_page
from kermitbot.study.database import Database
from kermitbot.study.models import Participant, SessionEvent
from tests.e2e.study_server import StudyServer

pytestmark = pytest.mark.browser

PRESSES = 12
"""Presses made while the connection is stalled: more than the resend pacing sends within a
step period, so a backlog is still queued when the next step is due."""


def vouched_time(message: dict[str, Any]) -> float | None:
    """The participant time up to which a message says every press has been sent."""
    if message["type"] == "clock" or message["type"] == "press":
        return float(message["t"])
    if message["type"] == "shown":
        return float(message.get("clock", message["t"]))
    return None


def test_nothing_with_a_time_overtakes_the_presses_being_resent(server: StudyServer) -> None:
    from playwright.sync_api import expect, sync_playwright

    connections: list[list[dict[str, Any]]] = []  # what the server got, per connection
    dropped: list[dict[str, Any]] = []  # what the page sent while its connection stalled
    received: list[dict[str, Any]] = []
    stalled: list[bool] = [False]
    routes: list[Any] = []

    def through(route: Any) -> None:
        upstream = route.connect_to_server()
        routes.append((route, upstream))
        arrived: list[dict[str, Any]] = []
        connections.append(arrived)

        def from_page(message: str | bytes) -> None:
            if stalled[0]:
                dropped.append(json.loads(message))
                return
            arrived.append(json.loads(message))
            upstream.send(message)

        def from_server(message: str | bytes) -> None:
            received.append(json.loads(message))
            route.send(message)

        route.on_message(from_page)
        upstream.on_message(from_server)

    def training_steps() -> int:
        return sum(m["type"] == "step" and m["phase"] == "training" for m in received)

    with sync_playwright() as p:
        browser = launch(p)
        page, errors = watched_page(browser)
        page.route_web_socket(re.compile(r".*/ws/.*"), through)
        token = begin_practice_training(
            page, f"{server.base}/study/e2e?PROLIFIC_PID=stall-1&STUDY_ID=s&SESSION_ID=x"
        )
        expect(page.locator("#overlay-title")).to_have_text("Training", timeout=15_000)
        page.click("#start")
        wait_until(page, lambda: training_steps() >= 2, "training never began")
        stalled[0] = True  # the network drops what the page sends; the server goes on
        for _ in range(PRESSES):
            page.keyboard.press("/")
            page.wait_for_timeout(130)
        route, upstream = routes[-1]
        stalled[0] = False
        upstream.close()
        route.close()
        expect(page.locator("#connection")).to_have_text("connected", timeout=10_000)
        wait_until(
            page,
            lambda: any(m["type"] == "run_end" and m["phase"] == "training" for m in received),
            "training never ended",
        )
        assert errors == []
        browser.close()

    lost = {m["seq"]: m["t"] for m in dropped if m["type"] == "press"}
    assert len(lost) == PRESSES
    after = connections[-1]  # the connection that resent them
    first_seen: dict[int, int] = {}
    for i, message in enumerate(after):
        if message["type"] == "press":
            first_seen.setdefault(message["seq"], i)
    assert lost.keys() <= first_seen.keys()  # every lost press was resent
    for i, message in enumerate(after):
        vouched = vouched_time(message)
        if vouched is None:
            continue
        overtaken = [seq for seq, t in lost.items() if t < vouched and first_seen[seq] > i]
        assert overtaken == [], (i, message, overtaken)

    db = Database(server.database_url)
    with db.session() as session:
        participant = session.scalar(select(Participant).where(Participant.token == token))
        assert participant is not None
        kinds = list(
            session.scalars(
                select(SessionEvent.kind).where(SessionEvent.participant_id == participant.id)
            )
        )
    db.dispose()
    assert "reconnect" in kinds or kinds.count("connect") >= 2  # the page did reconnect
    assert "late-press" not in kinds  # every resent press came before the clock passed it
