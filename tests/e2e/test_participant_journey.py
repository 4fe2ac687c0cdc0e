"""A participant's whole journey in a real headless Chromium against a real server process."""

from __future__ import annotations

import time

import pytest
from sqlalchemy import func, select

from kermitbot.harness.browser import ARROWS, launch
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


def test_participant_completes_the_study_in_chromium(server: StudyServer) -> None:
    from playwright.sync_api import expect, sync_playwright

    base, url = server.base, server.database_url
    started = time.time()
    with sync_playwright() as p:
        browser = launch(p)
        page = browser.new_page(viewport={"width": 1280, "height": 800})
        errors: list[str] = []
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.goto(f"{base}/study/e2e?PROLIFIC_PID=e2e-worker&STUDY_ID=st-1&SESSION_ID=se-1")
        expect(page.locator("h1")).to_contain_text("consent")
        page.check("input[name=agree]")
        page.click("button[type=submit]")
        expect(page.locator("h1")).to_have_text("Meet Kermitbot")
        for _ in range(3):
            page.click("#next")
        page.click("#begin")

        expect(page.locator("#overlay-title")).to_have_text("Driving practice")
        page.click("#start")
        expect(page.locator("#connection")).to_have_text("connected")
        robot = page.locator("#robot")
        for lap in range(2):
            for key in ARROWS:
                page.keyboard.press(key)
                page.wait_for_timeout(140)  # the client ignores moves closer than 120 ms
            if lap == 0:
                # at the water, then at the start one step and the pause later (1.25 s here)
                expect(robot).to_have_attribute("data-cell", "5,0")
                at_water = time.monotonic()
                expect(robot).to_have_attribute("data-cell", "4,0", timeout=5_000)
                assert time.monotonic() - at_water > 0.9
        expect(page.locator("#overlay-title")).to_have_text("Practice training", timeout=10_000)
        page.click("#start")
        for key in ["/", "z", "/"]:
            page.wait_for_timeout(300)
            page.keyboard.press(key)
        expect(page.locator("#overlay-title")).to_have_text("Training", timeout=10_000)
        page.click("#start")
        survey = page.locator("textarea[name=strategy]")
        presses = 0
        while not survey.is_visible():
            page.keyboard.press("/" if presses % 3 else "z")
            presses += 1
            page.wait_for_timeout(230)
            assert presses < 200, "training never ended"
        survey.fill("I rewarded moves towards the water.")
        page.check("input[name=learning][value='4']")
        page.click("#submit-survey")
        expect(page.locator("#completion-code")).to_have_text("E2E-OK")
        assert "cc=E2E-OK" in (page.get_attribute("#return", "href") or "")
        assert errors == []
        browser.close()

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
        assert len(logged) >= 5 and {f.value for f in logged} == {1.0, -1.0}
        assert {f.key for f in logged} == {"/", "z"}
        assert all(started - 5 < f.participant_time < time.time() + 5 for f in logged)
        # the page answered the run's end (no bounded wait), and every press reached the learner
        assert all(f.ordinal is not None for f in logged)
        assert max(shown) < (training.end_participant_time or 0) < max(shown) + 2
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
