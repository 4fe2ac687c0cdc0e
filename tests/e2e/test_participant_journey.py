"""A participant's whole journey against a real server process, in each of the three browser
engines Debian ships (Chromium, Firefox, WebKitGTK), written once over kermitbot.harness.engines."""

from __future__ import annotations

import time

import pytest
from sqlalchemy import func, select

from kermitbot.harness.browser import ARROWS
from kermitbot.harness.engines import ENGINES, HEIGHT, WIDTH, EnginePage, missing, open_page
from kermitbot.harness.journeys import RECORD_SENT, SENT_PRESSES
from kermitbot.study.database import Database
from kermitbot.study.models import (
    Credit,
    Participant,
    Press,
    Run,
    SessionEvent,
    Step,
    SurveyAnswer,
)
from tests.e2e.study_server import TRAINING_STEPS, StudyServer

pytestmark = pytest.mark.browser

USER_AGENT_MARK = {"chromium": "Chrome/", "firefox": "Firefox/", "webkit": "AppleWebKit/"}


def robot_cell(page: EnginePage) -> str | None:
    return page.attribute("#robot", "data-cell")


def journey(page: EnginePage, base: str) -> list[int]:
    """The journey from the study link to the completion code; returns the sequence numbers of
    the training presses the page sent."""
    page.goto(f"{base}/study/e2e?PROLIFIC_PID=e2e-worker&STUDY_ID=st-1&SESSION_ID=se-1")
    assert "consent" in (page.text("h1") or "")
    page.check("input[name=agree]")
    page.click("button[type=submit]")
    page.wait_for_text("h1", "Meet Kermitbot")
    for _ in range(3):
        page.click("#next")
    page.click("#begin")

    page.wait_for_text("#overlay-title", "Driving practice")
    page.evaluate(RECORD_SENT)
    page.click("#start")
    page.wait_for_text("#connection", "connected")
    for lap in range(2):
        for key in ARROWS:
            page.press(key)
            page.wait(140)  # the client ignores moves closer than 120 ms
        if lap == 0:
            # at the water, then at the start one step and the pause later (1.25 s here)
            page.wait_until(lambda: robot_cell(page) == "5,0", "never at the water")
            at_water = time.monotonic()
            page.wait_until(lambda: robot_cell(page) == "4,0", "never back at the start", 5)
            assert time.monotonic() - at_water > 0.9
    page.wait_for_text("#overlay-title", "Practice training")
    page.click("#start")
    for key in ["/", "z", "/"]:
        page.wait(300)
        page.press(key)
    page.wait_for_text("#overlay-title", "Training")
    page.click("#start")
    presses = 0
    while not page.shows("textarea[name=strategy]"):  # the survey, once training ends
        page.press("/" if presses % 3 else "z")
        presses += 1
        page.wait(230)
        assert presses < 200, "training never ended"
    page.wait_for_visible("textarea[name=strategy]")
    sent = [int(seq) for seq in page.evaluate(SENT_PRESSES) or []]
    page.fill("textarea[name=strategy]", "I rewarded good moves.")
    page.click("input[name=learning][value='4']")
    page.click("#submit-survey")
    page.wait_for_text("#completion-code", "E2E-OK")
    assert "cc=E2E-OK" in (page.attribute("#return", "href") or "")
    return sent


@pytest.mark.parametrize("engine", ENGINES)
def test_participant_completes_the_study(server: StudyServer, engine: str) -> None:
    absent = missing(engine)
    assert absent is None, f"{engine} needs {absent} (scripts/test installs them)"
    base, url = server.base, server.database_url
    started = time.time()
    with open_page(engine) as page:
        sent = journey(page, base)
        assert page.errors() == []

    db = Database(url)
    with db.session() as session:
        participant = session.scalar(select(Participant))
        assert participant is not None and participant.stage == "complete"
        assert participant.prolific_pid == "e2e-worker" and participant.completed_at is not None
        runs = {r.phase: r for r in session.scalars(select(Run))}
        assert runs["control"].goals == 2
        training = runs["training"]
        assert training.steps == TRAINING_STEPS and training.end_reason == "steps"
        steps = session.scalars(select(Step).where(Step.run_id == training.id)).all()
        assert len(steps) == TRAINING_STEPS
        shown = [s.shown_time for s in steps if s.shown_time is not None]
        assert len(shown) == TRAINING_STEPS
        assert all(started - 5 < t < time.time() + 5 for t in shown)  # the browser's clock
        logged = session.scalars(select(Press).where(Press.run_id == training.id)).all()
        # every press the page sent is stored, once
        assert sorted(f.seq for f in logged) == sorted(set(sent)) and len(sent) >= 5
        assert {f.value for f in logged} == {1.0, -1.0}
        assert {f.key for f in logged} == {"/", "z"}
        assert {f.code for f in logged} == {"Slash", "KeyZ"}
        assert all(started - 5 < f.participant_time < time.time() + 5 for f in logged)
        # the page answered the run's end (no bounded wait), and every press reached the learner
        assert all(f.ordinal is not None for f in logged)
        assert max(shown) < (training.end_participant_time or 0) < max(shown) + 2
        # the page measured its display during each run and said so when the run stopped
        displays = {
            e.run_id: e.detail
            for e in session.scalars(select(SessionEvent).where(SessionEvent.kind == "display"))
        }
        shown_by = displays[training.id]
        assert USER_AGENT_MARK[engine] in shown_by["user_agent"], shown_by
        assert 4 < shown_by["frame_period_ms"] < 100 and shown_by["frames"] > 50, shown_by
        # the window's inner size: the engine's own toolbars take some of its height
        assert WIDTH - 20 <= shown_by["window_width"] <= WIDTH, shown_by
        assert HEIGHT - 150 <= shown_by["window_height"] <= HEIGHT, shown_by
        assert shown_by["device_pixel_ratio"] > 0 and runs["practice"].id in displays
        kinds = set(session.scalars(select(SessionEvent.kind)))
        assert not kinds & {"stop-unconfirmed", "late-press", "protocol-error"}, kinds
        # the page's clock reports are what steps finished on, besides its shown and press times
        reported = set(shown) | {f.participant_time for f in logged}
        assert any(s.participant_now not in reported for s in steps if s.participant_now)
        credited = session.scalar(
            select(func.count(func.distinct(Credit.press_seq))).where(Credit.run_id == training.id)
        )
        assert credited is not None and credited >= len(logged) - 2
        assert session.scalar(select(func.count()).select_from(SurveyAnswer)) == 3
    db.dispose()
