"""axe-core on every participant page (in Chromium, Firefox and WebKitGTK) and every admin page
(in Chromium), in the states a participant or an experimenter meets: no serious or critical
violation (WCAG 2 A and AA: names and roles, text contrast of at least 4.5:1, headings,
labels)."""

from __future__ import annotations

import asyncio
import json
import threading

import pytest
from sqlalchemy import select

from kermitbot.clients.bots import BotResult, run_bots
from kermitbot.harness.accessibility import serious_violations
from kermitbot.harness.engines import ENGINES, HEIGHT, WIDTH, EnginePage, PlaywrightPage, open_page
from kermitbot.harness.journeys import drive_to_the_water_twice, start_and_wait_for_the_first_step
from kermitbot.study.database import Database
from kermitbot.study.models import Run
from tests.e2e.study_server import ADMIN_PASSWORD, StudyServer

pytestmark = pytest.mark.browser


class Audit:
    """axe's findings, page state by page state."""

    def __init__(self, page: EnginePage) -> None:
        self.page = page
        self.found: dict[str, list[dict[str, object]]] = {}

    def __call__(self, state: str) -> None:
        violations = serious_violations(self.page)
        if violations:
            self.found[state] = violations


@pytest.mark.parametrize("engine", ENGINES)
def test_every_participant_page_passes_axe(server: StudyServer, engine: str) -> None:
    with open_page(engine) as page:
        audit = Audit(page)
        page.goto(f"{server.base}/")
        audit("home")
        if isinstance(page, PlaywrightPage):  # a window resized under the page
            page.page.set_viewport_size({"width": 800, "height": 500})
            page.goto(f"{server.base}/study/e2e?PROLIFIC_PID=axe-small")
            page.wait_for_visible("#device-message")
            audit("a window too small, asked to grow")
            page.page.set_viewport_size({"width": WIDTH, "height": HEIGHT})
            page.wait_until(lambda: page.shows("input[name=agree]"), "the page never went on")
        page.goto(f"{server.base}/study/e2e?PROLIFIC_PID=axe-1")
        audit("consent")
        page.check("input[name=agree]")
        page.click("button[type=submit]")
        for number in range(1, 4):
            page.wait_for_visible("#next")
            audit(f"instructions {number}")
            page.click("#next")
        page.wait_for_visible("#begin")
        audit("instructions 4")
        page.click("#begin")
        page.wait_for_text("#overlay-title", "Driving practice")
        audit("task: driving practice's instructions")
        page.click("#start")
        page.wait_for_text("#connection", "connected")
        audit("task: driving")
        drive_to_the_water_twice(page)
        page.wait_for_text("#overlay-title", "Practice training")
        start_and_wait_for_the_first_step(page)
        page.press("x")  # neither trainer key: the page says which keys to use
        page.wait_for_visible("#key-hint")
        # a reward shown on the legend, as the page shows it for a quarter of a second
        page.evaluate(
            """() => document.querySelector("#legend .key.reward").classList.add("pressed")"""
        )
        audit("task: practice training, a press and another key answered")
        page.wait_for_text("#overlay-title", "Training")
        page.click("#start")
        page.wait_until(lambda: page.shows("textarea[name=strategy]"), "training never ended")
        audit("survey")
        page.fill("textarea[name=strategy]", "ok")
        page.click("input[name=learning][value='4']")
        page.click("#submit-survey")
        page.wait_for_text("#completion-code", "E2E-OK")
        audit("completion")
        assert page.errors() == []
    assert audit.found == {}, json.dumps(audit.found, indent=1)


def test_every_admin_page_passes_axe(server: StudyServer) -> None:
    bots: list[BotResult] = []
    bot = threading.Thread(target=lambda: bots.extend(asyncio.run(run_bots(server.base, "e2e", 1))))
    with open_page("chromium") as page:
        audit = Audit(page)
        page.goto(f"{server.base}/admin")
        audit("log in")
        page.evaluate(
            """(password) => {
                 document.querySelector("input[name=username]").value = "admin";
                 document.querySelector("input[name=password]").value = password;
               }""",
            ADMIN_PASSWORD,
        )
        page.click("#login")
        page.wait_for_visible("#preset")
        audit("experiments")
        bot.start()
        page.goto(f"{server.base}/admin/experiments/e2e")
        page.wait_until(lambda: page.shows("#sessions a.watch"), "no live session listed", 30)
        audit("experiment, with a live session")
        page.click("#sessions a.watch")
        page.wait_until(lambda: page.attribute("#robot", "transform") is not None, "not watched")
        audit("watching a live session")
        bot.join(timeout=60)
        assert [b.completed for b in bots] == [True], bots
        for path in (
            "/admin/experiments/e2e",
            "/admin/experiments/e2e/participants",
            "/admin/experiments/e2e/consent-preview",
            "/admin/audit",
            "/admin/sessions",
            f"/admin/runs/{training_run(server)}/replay",
        ):
            page.goto(f"{server.base}{path}")
            page.wait(300)  # the page's own script fills it in
            audit(path)
        page.wait_until(lambda: page.attribute("#replay", "data-ready") == "yes", "no replay")
        audit("a replay, loaded")
        assert page.errors() == []
    assert audit.found == {}, json.dumps(audit.found, indent=1)


def training_run(server: StudyServer) -> int:
    db = Database(server.database_url)
    try:
        with db.session() as session:
            run_id = session.scalar(select(Run.id).where(Run.phase == "training"))
            assert run_id is not None
            return run_id
    finally:
        db.dispose()
