"""An experimenter's own map, in a real headless Chromium: the admin's editor refuses a map
that cannot be a task, saying what is wrong and where, previews a good one as participants
will see it with the target behaviour's arrows, creates the experiment on it, and a
participant reads what to teach, then drives and trains on that map to the completion
code."""

from __future__ import annotations

from pathlib import Path

import pytest
from sqlalchemy import select

from app.main import prepare_database
from app.settings import Settings
from kermitbot.harness.browser import launch
from kermitbot.harness.live_server import live_server
from kermitbot.study.database import Database
from kermitbot.study.models import Participant, Run

pytestmark = pytest.mark.browser
PASSWORD = "custom map admin password"
CORRIDOR = """\
+---+---+---+---+
| S   .   .   G |
+   +---+---+   +
| .   .   .   . |
+---+---+---+---+
"""
ALONG_THE_TOP = """\
+---+---+---+---+
| >   >   >   G |
+   +---+---+   +
| ^   .   .   . |
+---+---+---+---+
"""
WALLED = """\
+---+---+---+
| S   G | . |
+   +   +   +
| .   . | . |
+---+---+---+
"""


def test_a_custom_map_from_the_admins_editor_to_the_completion_code(tmp_path: Path) -> None:
    from playwright.sync_api import expect, sync_playwright

    url = f"sqlite:///{tmp_path / 'map.db'}"
    prepare_database(Settings(database_url=url, admin_password=PASSWORD)).dispose()
    env = {"step_ms": "250", "practice_steps": "6", "secret_key": "map"}
    with live_server(url, **env) as base, sync_playwright() as p:
        browser = launch(p)
        page = browser.new_page(viewport={"width": 1366, "height": 768})
        errors: list[str] = []
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.goto(f"{base}/admin")
        page.fill("input[name=username]", "admin")
        page.fill("input[name=password]", PASSWORD)
        page.click("#login")
        form = page.locator("#custom-form")
        form.locator("input[name=slug]").fill("own-map")
        form.locator("input[name=name_0]").fill("VI-own")
        form.locator("input[name=max_steps_0]").fill("16")
        form.locator("input[name=map_name]").fill("corridor")
        form.locator("textarea[name=map_text]").fill(WALLED)
        form.locator("[data-map-preview]").click()
        expect(form.locator(".map-problems li")).to_have_text(
            "line 2, column 11: the water cannot be reached from 2 open cells: (2, 0), (2, 1) "
            "(open a wall, or mark them # )"
        )
        # created anyway, it is refused with the same words
        form.locator("button[type=submit]").click()
        expect(page.locator("body")).to_contain_text("the water cannot be reached")
        page.go_back()
        form = page.locator("#custom-form")
        form.locator("textarea[name=map_text]").fill(CORRIDOR)
        form.locator("details summary").click()  # the target behaviour
        form.locator("input[name=behaviour_description]").fill("Drive along the top row.")
        form.locator("textarea[name=behaviour_text]").fill(ALONG_THE_TOP)
        form.locator("[data-map-preview]").click()
        expect(form.locator(".map-board svg")).to_be_visible()
        expect(form.locator("[data-map-result]")).to_contain_text("shortest path 3 moves")
        expect(form.locator(".map-board .behaviour line")).to_have_count(4)
        form.locator("button[type=submit]").click()
        expect(page.locator("#status")).to_have_text("open")

        participant = browser.new_page(viewport={"width": 1366, "height": 768})
        participant.on("pageerror", lambda e: errors.append(str(e)))
        participant.goto(f"{base}/study/own-map?PROLIFIC_PID=map-1&STUDY_ID=s&SESSION_ID=x")
        participant.check("input[name=agree]")
        participant.click("button[type=submit]")
        # what to teach, in words and as arrows on the map
        expect(participant.locator(".instructions")).to_contain_text("Drive along the top row.")
        expect(participant.locator("#behaviour-picture .behaviour line")).to_have_count(4)
        for _ in range(3):
            participant.click("#next")
        participant.click("#begin")
        participant.click("#start")
        robot = participant.locator("#robot")
        for _ in range(2):  # to the water twice, along the corridor's top row
            expect(robot).to_have_attribute("data-cell", "0,0", timeout=5_000)
            for _ in range(3):
                participant.keyboard.press("ArrowRight")
                participant.wait_for_timeout(160)
        participant.locator("#journey li.current[data-stage=practice]").wait_for(timeout=10_000)
        participant.click("#start")
        participant.locator("#journey li.current[data-stage=training]").wait_for(timeout=10_000)
        board = participant.locator("#board").bounding_box()
        # the board has the map's proportions (its drawing has a margin of 6 of a cell's 100)
        assert board is not None
        assert board["width"] / board["height"] == pytest.approx(412 / 212, rel=0.005)
        participant.click("#start")
        survey = participant.locator("textarea[name=strategy]")
        presses = 0
        while not survey.is_visible():
            participant.keyboard.press("/")
            presses += 1
            participant.wait_for_timeout(250)
            assert presses < 100, "training never ended"
        survey.fill("Rewarded moves to the right.")
        participant.click("#submit-survey")
        expect(participant.locator("#completion-code")).to_be_visible()
        assert errors == []
        browser.close()

    db = Database(url)
    with db.session() as session:
        done = session.scalar(select(Participant).where(Participant.prolific_pid == "map-1"))
        assert done is not None and done.stage == "complete"
        runs = {r.phase: r for r in session.scalars(select(Run))}
        assert runs["control"].goals == 2
        for phase in ("control", "training"):
            assert runs[phase].run_spec["task"]["map_text"] == CORRIDOR
        assert runs["training"].steps == 16
    db.dispose()
