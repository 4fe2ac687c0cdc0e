"""What a participant sees on each page, measured in a real headless Chromium: which overlays
and legends are visible in each part, how long a press is acknowledged, that a phase change
never draws the old map's cell on the new map, the progress bar, and the return to Prolific."""

from __future__ import annotations

import re
import time
from typing import Any

import pytest

from agent.gridworld import load_map
from kermitbot.harness.browser import (
    consent_and_read_the_instructions,
    drive_to_the_water_twice,
    launch,
)
from tests.e2e.study_server import StudyServer

pytestmark = pytest.mark.browser

# Every cell the robot is drawn at, with the width of the map it is drawn on (the robot is
# redrawn by attribute on #robot; a new map makes a new #robot).
RECORD_ROBOT_CELLS = """
window.robotCells = [];
new MutationObserver((records) => {
  for (const r of records) {
    const robot = r.type === "attributes" ? r.target : document.getElementById("robot");
    if (!robot || robot.id !== "robot" || !robot.dataset.cell) continue;
    const svg = robot.ownerSVGElement;
    window.robotCells.push([svg.viewBox.baseVal.width, robot.dataset.cell]);
  }
}).observe(document, { subtree: true, attributes: true, attributeFilter: ["data-cell"] });

// Every state of the overlay, as [title, text, overlay visible, Start visible], when it
// changes; kept in the tab's session storage, across the page's own navigations.
window.overlayStates = JSON.parse(sessionStorage.getItem("overlayStates") || "[]");
new MutationObserver(() => {
  const title = document.getElementById("overlay-title");
  if (!title) return;
  const shown = (el) => el.checkVisibility();
  const now = [title.textContent, document.getElementById("overlay-text").textContent,
    shown(document.getElementById("overlay")), shown(document.getElementById("start"))];
  const last = window.overlayStates[window.overlayStates.length - 1];
  if (!last || last.some((v, i) => v !== now[i])) {
    window.overlayStates.push(now);
    sessionStorage.setItem("overlayStates", JSON.stringify(window.overlayStates));
  }
}).observe(document, { subtree: true, childList: true, characterData: true, attributes: true });
"""

# For one second after a press, the time each acknowledgement is visible: the ring around
# the board (its computed opacity), the ring around the robot, the key on the legend.
MEASURE_ACKNOWLEDGEMENT = """
(kind) => new Promise((resolve) => {
  const seen = { board: 0, robot: 0, legend: 0 };
  let last = performance.now();
  const began = last;
  const visible = (el) => el && Number(getComputedStyle(el).opacity) > 0.5;
  function frame(now) {
    const dt = now - last;
    last = now;
    if (visible(document.getElementById("flash"))) seen.board += dt;
    const halo = document.getElementById("halo");
    if (halo && halo.classList.contains(kind) && visible(halo)) seen.robot += dt;
    if (document.querySelector(`.key.${kind}.pressed`)) seen.legend += dt;
    if (now - began < 1000) requestAnimationFrame(frame);
    else resolve(seen);
  }
  requestAnimationFrame(frame);
  const reward = kind === "reward";
  document.dispatchEvent(new KeyboardEvent("keydown",
    { key: reward ? "/" : "z", code: reward ? "Slash" : "KeyZ", bubbles: true }));
})
"""


def visible_ids(page: Any, ids: list[str]) -> set[str]:
    return {i for i in ids if page.locator(f"#{i}").is_visible()}


def visible_feedback_keys(page: Any) -> int:
    keys = page.locator("[data-press-key]")
    return sum(keys.nth(i).is_visible() for i in range(keys.count()))


def test_each_part_shows_what_it_says_and_nothing_else(server: StudyServer) -> None:
    from playwright.sync_api import expect, sync_playwright

    practice = load_map("practice")
    with sync_playwright() as p:
        browser = launch(p)
        page = browser.new_page(viewport={"width": 1366, "height": 768})
        errors: list[str] = []
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.add_init_script(RECORD_ROBOT_CELLS)
        # Prolific itself is not reachable from the test: a page of our own stands in for it
        page.route(
            re.compile(r"https://app\.prolific\.com/.*"),
            lambda route: route.fulfill(body="<h1>Prolific</h1>", content_type="text/html"),
        )
        page.goto(f"{server.base}/study/e2e?PROLIFIC_PID=pp-1&STUDY_ID=st-1&SESSION_ID=se-1")
        journey = page.locator("#journey-left")
        expect(journey).to_have_text(re.compile(r"^Part 1 of 6 · about \d+ min left$"))
        minutes = int(re.findall(r"about (\d+) min", journey.inner_text())[0])
        assert f"about {minutes} minutes" in page.locator(".card").inner_text()
        page.check("input[name=agree]")
        page.click("button[type=submit]")
        expect(journey).to_contain_text("Part 2 of 6")
        for _ in range(2):
            page.click("#next")
        # page 3's caption lies inside its picture
        inside = page.evaluate(
            """() => [...document.querySelectorAll("svg.illustration.wide text")].every((t) => {
                 const box = t.getBBox(), view = t.ownerSVGElement.viewBox.baseVal;
                 return box.x + box.width <= view.x + view.width; })"""
        )
        assert inside
        page.click("#next")
        page.click("#begin")

        # driving practice: Start on the overlay; arrow-key help, no feedback keys
        expect(page.locator("#overlay-title")).to_have_text("Driving practice")
        expect(journey).to_contain_text("Part 3 of 6")
        assert visible_ids(page, ["overlay", "start", "control-help"]) == {
            "overlay",
            "start",
            "control-help",
        }
        assert visible_feedback_keys(page) == 0
        page.click("#start")
        assert visible_ids(page, ["overlay", "start"]) == set()
        drive_to_the_water_twice(page)

        # practice: the new map's start first, never a cell of the driving map on it
        expect(page.locator("#overlay-title")).to_have_text("Practice training", timeout=10_000)
        expect(journey).to_contain_text("Part 4 of 6")
        assert visible_feedback_keys(page) == 2 and not page.locator("#control-help").is_visible()
        board = page.locator("#board").bounding_box()
        assert board is not None
        drawn_ratio = (practice.width * 100 + 12) / (practice.height * 100 + 12)
        assert board["width"] / board["height"] == pytest.approx(drawn_ratio, rel=0.005)
        before = page.inner_text("#counts")
        page.click("#start")
        # presses count from the first step on screen (its count of steps left changes)
        page.wait_for_function(
            "(t) => document.getElementById('counts').textContent !== t", arg=before
        )
        acknowledged = page.evaluate(MEASURE_ACKNOWLEDGEMENT, "reward")
        assert min(acknowledged.values()) >= 150, acknowledged
        acknowledged = page.evaluate(MEASURE_ACKNOWLEDGEMENT, "punish")
        assert min(acknowledged.values()) >= 150, acknowledged

        expect(page.locator("#overlay-title")).to_have_text("Training", timeout=10_000)
        practice_width = practice.width * 100 + 12
        drawn = [
            cell for width, cell in page.evaluate("window.robotCells") if width == practice_width
        ]
        x, y = practice.start
        assert drawn and drawn[0] == f"{x},{y}"
        assert all(
            (int(c.split(",")[0]), int(c.split(",")[1])) in practice.open_cells for c in drawn
        )

        expect(journey).to_contain_text("Part 5 of 6")
        page.click("#start")
        survey = page.locator("textarea[name=strategy]")
        survey.wait_for(timeout=30_000)
        expect(journey).to_contain_text("Part 6 of 6")
        # the end of each part: "Well done!" without a Start button
        states = page.evaluate("window.overlayStates")
        ends = {
            (text, shown, start) for title, text, shown, start in states if title == "Well done!"
        }
        assert ends == {
            ("Get ready for the next part…", True, False),
            ("Training is over. One moment…", True, False),
        }, states
        survey.fill("Rewarded moves towards the water.")
        page.click("#submit-survey")

        # the code, a countdown, and the return to Prolific without a click
        expect(page.locator("#completion-code")).to_have_text("E2E-OK")
        expect(page.locator("#countdown")).to_have_text(re.compile(r"^\d+$"))
        shown_at = time.monotonic()
        page.wait_for_url(re.compile(r"https://app\.prolific\.com/.*cc=E2E-OK"), timeout=20_000)
        assert time.monotonic() - shown_at > 5
        assert errors == []
        browser.close()


def test_a_lost_connection_shows_only_its_message(server: StudyServer) -> None:
    from playwright.sync_api import expect, sync_playwright

    with sync_playwright() as p:
        browser = launch(p)
        page = browser.new_page(viewport={"width": 1366, "height": 768})
        sockets: list[Any] = []

        def through(route: Any) -> None:
            route.connect_to_server()
            sockets.append(route)

        page.route_web_socket(re.compile(r".*/ws/.*"), through)
        page.goto(f"{server.base}/study/e2e?PROLIFIC_PID=pp-2&STUDY_ID=st-1&SESSION_ID=se-2")
        consent_and_read_the_instructions(page)
        page.click("#start")
        expect(page.locator("#connection")).to_have_text("connected")
        sockets[-1].close()
        expect(page.locator("#overlay-title")).to_have_text("Connection lost")
        assert visible_ids(page, ["overlay", "start"]) == {"overlay"}
        # the page connects again and the part goes on where it was
        expect(page.locator("#connection")).to_have_text("connected", timeout=10_000)
        assert len(sockets) >= 2
        browser.close()
