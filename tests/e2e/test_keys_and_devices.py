"""Keyboards and devices in a real headless Chromium: a German experiment on a German keyboard
layout (the study's physical keys, labelled as that layout types them), and the polite page a
touch-only device or a too-small window gets before consent."""

from __future__ import annotations

from typing import Any

import pytest
from sqlalchemy import select

from kermitbot.harness.browser import drive_to_the_water_twice, launch
from kermitbot.study.database import Database
from kermitbot.study.models import Experiment, Participant, Press, Refusal, Run
from tests.e2e.study_server import StudyServer

pytestmark = pytest.mark.browser

# What Chromium's keyboard API answers on a German layout: the key right of "." types "-",
# and the bottom row starts with "y".
GERMAN_LAYOUT = """
Object.defineProperty(navigator, "keyboard", { value: {
  getLayoutMap: async () => new Map([["Slash", "-"], ["KeyZ", "y"], ["Digit7", "7"]]),
} });
"""
PRESS = """([key, code]) => document.dispatchEvent(
  new KeyboardEvent("keydown", { key, code, bubbles: true }))"""


def set_experiment(url: str, **settings: Any) -> None:
    db = Database(url)
    with db.transaction() as session:
        experiment = session.scalar(select(Experiment).where(Experiment.slug == "e2e"))
        assert experiment is not None
        experiment.settings = {**experiment.settings, **settings}
    db.dispose()


def test_a_german_participant_on_a_german_layout(server: StudyServer) -> None:
    from playwright.sync_api import expect, sync_playwright

    set_experiment(server.database_url, language="de")
    with sync_playwright() as p:
        browser = launch(p)
        page = browser.new_page(viewport={"width": 1366, "height": 768}, locale="de-DE")
        errors: list[str] = []
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.add_init_script(GERMAN_LAYOUT)
        page.goto(f"{server.base}/study/e2e?PROLIFIC_PID=de-1&STUDY_ID=s&SESSION_ID=x")
        expect(page.locator("h1")).to_have_text(
            "Einem Roboter etwas beibringen: Einwilligung zur Teilnahme"
        )
        page.check("input[name=agree]")
        page.click("button[type=submit]")
        page.click("#next")
        expect(page.locator("h1")).to_have_text("Ihre zwei Tasten")
        expect(page.locator(".keys .reward kbd")).to_have_text("-")
        expect(page.locator(".keys .punish kbd")).to_have_text("y")
        page.click("#next")
        page.click("#next")
        page.click("#begin")
        expect(page.locator("#overlay-title")).to_have_text("Fahrübung")
        page.click("#start")
        drive_to_the_water_twice(page)
        expect(page.locator("#overlay-title")).to_have_text("Übungstraining", timeout=10_000)
        expect(page.locator("#overlay-text")).to_contain_text(
            "Drücken Sie - zum Belohnen und y zum Bestrafen."
        )
        expect(page.locator("#legend .reward kbd")).to_have_text("-")
        before = page.inner_text("#counts")
        page.click("#start")
        page.wait_for_function(
            "(t) => document.getElementById('counts').textContent !== t", arg=before
        )
        # "/" on a German layout is Shift+7: typed "/", physical key Digit7, not a trainer key
        for key, code in [("-", "Slash"), ("y", "KeyZ"), ("/", "Digit7")]:
            page.evaluate(PRESS, [key, code])
            page.wait_for_timeout(100)
        expect(page.locator("#overlay-title")).to_have_text("Training", timeout=10_000)
        assert errors == []
        browser.close()

    db = Database(server.database_url)
    with db.session() as session:
        practice = session.scalar(select(Run).where(Run.phase == "practice"))
        assert practice is not None
        presses = session.scalars(select(Press).where(Press.run_id == practice.id)).all()
        assert [(f.key, f.code, f.value) for f in presses] == [
            ("-", "Slash", 1.0),
            ("y", "KeyZ", -1.0),
        ]
    db.dispose()


def test_a_touch_only_device_is_refused_politely_before_consent(server: StudyServer) -> None:
    from playwright.sync_api import expect, sync_playwright

    with sync_playwright() as p:
        browser = launch(p)
        phone = browser.new_context(
            viewport={"width": 390, "height": 844}, has_touch=True, is_mobile=True
        )
        page = phone.new_page()
        page.goto(f"{server.base}/study/e2e?PROLIFIC_PID=phone-1&STUDY_ID=s&SESSION_ID=x")
        expect(page.locator("h1")).to_have_text("Please use a computer")
        assert not page.locator("input[name=agree]").is_visible()
        browser.close()
    assert refusals(server.database_url, "phone-1") == ["device-touch-only"]


def test_a_small_window_is_asked_to_grow_and_then_goes_on(server: StudyServer) -> None:
    from playwright.sync_api import expect, sync_playwright

    with sync_playwright() as p:
        browser = launch(p)
        page = browser.new_page(viewport={"width": 800, "height": 500})
        page.goto(f"{server.base}/study/e2e?PROLIFIC_PID=small-1&STUDY_ID=s&SESSION_ID=x")
        expect(page.locator("h1")).to_have_text("Please make the window larger")
        expect(page.locator("#device-message")).to_contain_text("at least 900 × 600 pixels")
        page.set_viewport_size({"width": 1366, "height": 768})
        expect(page.locator("input[name=agree]")).to_be_visible()
        page.check("input[name=agree]")
        page.click("button[type=submit]")
        expect(page.locator("h1")).to_have_text("Meet Kermitbot")
        browser.close()
    assert refusals(server.database_url, "small-1") == ["device-small-window"]


def refusals(url: str, prolific_pid: str) -> list[str]:
    db = Database(url)
    with db.session() as session:
        participant = session.scalar(
            select(Participant).where(Participant.prolific_pid == prolific_pid)
        )
        assert participant is not None
        reasons = list(
            session.scalars(select(Refusal.reason).where(Refusal.participant_id == participant.id))
        )
    db.dispose()
    return reasons
