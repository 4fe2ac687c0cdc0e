"""A step that reaches the page only in the hello of its next connection (sent while the
connection was going down, or committed by a server that died before sending it) is drawn
then and reported shown at that frame, in a real Chromium against a real server: without the
report the step would have no time on screen, and its presses would credit the step before."""

from __future__ import annotations

import json
import re
from typing import Any

import pytest

from kermitbot.harness.browser import begin_practice_training, launch, wait_until, watched_page
from kermitbot.study.models import Step
from tests.e2e.study_server import StudyServer, practice_steps

pytestmark = pytest.mark.browser

LOST_STEP = 2
"""The practice step the page never receives as a step message."""


def test_a_step_first_drawn_from_the_hello_is_reported_shown(server: StudyServer) -> None:
    from playwright.sync_api import expect, sync_playwright

    sent: list[dict[str, Any]] = []  # everything the page sent, over every connection
    routes: list[Any] = []
    lost: list[Any] = []  # the route that lost the step

    def through(route: Any) -> None:
        upstream = route.connect_to_server()
        routes.append((route, upstream))

        def from_page(message: str | bytes) -> None:
            sent.append(json.loads(message))
            upstream.send(message)

        def from_server(message: str | bytes) -> None:
            data = json.loads(message)
            if route in lost:
                return  # this connection is going down: nothing more reaches the page
            step = data["type"] == "step" and (data["phase"], data["step"])
            lost_step = step == ("practice", LOST_STEP)
            if lost_step and not lost:
                lost.append(route)
                return
            route.send(message)

        route.on_message(from_page)
        upstream.on_message(from_server)

    with sync_playwright() as p:
        browser = launch(p)
        page, errors = watched_page(browser)
        page.route_web_socket(re.compile(r".*/ws/.*"), through)
        token = begin_practice_training(
            page, f"{server.base}/study/e2e?PROLIFIC_PID=lost-1&STUDY_ID=s&SESSION_ID=x"
        )
        wait_until(page, lambda: bool(lost), "the practice never reached the lost step", 10)
        route, upstream = routes[-1]
        upstream.close()
        route.close()
        expect(page.locator("#connection")).to_have_text("connected", timeout=10_000)
        expect(page.locator("#overlay-title")).to_have_text("Training", timeout=15_000)
        assert errors == []
        browser.close()

    reported = {
        m["step"]: m["t"] for m in sent if m["type"] == "shown" and m.get("phase") == "practice"
    }
    stored = dict(practice_steps(server.database_url, token, Step.index, Step.shown_time))
    # the lost step was reported once its hello drew it, after every step before it
    assert LOST_STEP in reported
    assert reported[LOST_STEP] > reported[LOST_STEP - 1]
    # every step of the practice has the time the page said it was shown, the lost one too
    assert stored == reported
