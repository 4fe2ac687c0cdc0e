"""The page's one report a step, in a real Chromium against a real server: each step's "shown"
report waits until the step's credit window has passed and carries the page's clock, no
separate clock report is sent between reconnections, a report still held goes before the
page's answer to ``stop``, and the server stores the time a report sent at the frame would
have arrived (``docs/protocol.md``)."""

from __future__ import annotations

import json
from typing import Any

import pytest

from kermitbot.harness.browser import begin_practice_training, launch, watched_page
from kermitbot.study.models import Step
from tests.e2e.study_server import StudyServer, practice_steps

pytestmark = pytest.mark.browser

TIMER_SLACK_S = 0.002
"""How early a browser's clock may read at a timer's firing (its clock's coarsening)."""


def test_each_step_is_reported_once_its_credit_window_has_passed(server: StudyServer) -> None:
    from playwright.sync_api import expect, sync_playwright

    sent: list[dict[str, Any]] = []
    received: list[dict[str, Any]] = []

    def watch(ws: Any) -> None:
        ws.on("framesent", lambda payload: sent.append(json.loads(payload)))
        ws.on("framereceived", lambda payload: received.append(json.loads(payload)))

    with sync_playwright() as p:
        browser = launch(p)
        page, errors = watched_page(browser)
        page.on("websocket", watch)
        token = begin_practice_training(
            page, f"{server.base}/study/e2e?PROLIFIC_PID=held-1&STUDY_ID=s&SESSION_ID=x"
        )
        expect(page.locator("#overlay-title")).to_have_text("Training", timeout=15_000)
        assert errors == []
        browser.close()

    hellos = [m for m in received if m["type"] == "hello"]
    window_s = next(m["credit_window_ms"] for m in hellos if m["phase"] == "practice") / 1000
    guard_s = hellos[0]["clock_guard_ms"] / 1000
    practice = [m for m in sent if m.get("phase") == "practice"]
    reports = [m for m in practice if m["type"] == "shown"]
    first = {m["step"]: m for m in reversed(reports)}  # a resent report repeats the first
    steps = [m["step"] for m in received if m["type"] == "step" and m["phase"] == "practice"]
    assert sorted(first) == steps
    # the steps are 250 ms apart, so each report waits past the next step or two; the last
    # step's is still held when the server says stop (250 ms after it) and goes at once
    for step, report in first.items():
        assert report["clock"] + guard_s >= report["t"], report  # sent after the frame
        if step != steps[-1]:
            assert report["clock"] >= report["t"] + window_s - TIMER_SLACK_S, report
    kinds = [m["type"] for m in practice]
    assert kinds.index("stopped") > max(i for i, k in enumerate(kinds) if k == "shown")
    # clock reports only after a connection's hello, never one a step
    assert sum(m["type"] == "clock" for m in sent) <= len(hellos)

    stored = practice_steps(
        server.database_url,
        token,
        Step.index,
        Step.shown_time,
        Step.server_time,
        Step.shown_server_time,
    )
    assert {index: shown for index, shown, _, _ in stored} == {
        step: m["t"] for step, m in first.items()
    }
    # from the step's send to its report's arrival less the page's hold: a round trip on
    # loopback and a frame, far less than the hold itself
    for _, _, sent_at, arrived in stored:
        assert arrived is not None and -0.05 < arrived - sent_at < window_s
