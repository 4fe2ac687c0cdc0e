"""Debian's Chromium driven by Playwright, as the browser tests and the screenshots drive it."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking"]
# a lap of the driving practice's Loop-Maze, from the start to the water
ARROWS = ["ArrowLeft"] * 4 + ["ArrowDown"] * 5 + ["ArrowRight"] * 5 + ["ArrowUp"] * 5


def launch(playwright: Any) -> Any:
    """Debian's Chromium, headless (no browser is downloaded at run time)."""
    return playwright.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)


def watched_page(browser: Any) -> tuple[Any, list[str]]:
    """A desktop-sized page, and the list its uncaught script errors are collected in."""
    page = browser.new_page(viewport={"width": 1366, "height": 768})
    errors: list[str] = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    return page, errors


def wait_until(page: Any, condition: Callable[[], bool], what: str, seconds: float = 20) -> None:
    """Let the page run until ``condition()`` holds; fails saying ``what`` after ``seconds``."""
    deadline = time.monotonic() + seconds
    while not condition():
        assert time.monotonic() < deadline, what
        page.wait_for_timeout(20)


def consent_and_read_the_instructions(page: Any) -> None:
    """From the consent page to the task page, as a participant who agrees and reads on."""
    page.check("input[name=agree]")
    page.click("button[type=submit]")
    for _ in range(3):
        page.click("#next")
    page.click("#begin")


def drive_to_the_water_twice(page: Any, wait_between_ms: int = 140) -> None:
    """The driving practice, as a participant drives it (the page ignores moves closer than
    120 ms)."""
    for _ in range(2):
        for key in ARROWS:
            page.keyboard.press(key)
            page.wait_for_timeout(wait_between_ms)


def begin_practice_training(page: Any, study_url: str) -> str:
    """From a participant's study link to a running practice training, as a participant who
    consents, reads on and drives to the water twice; returns the participant's token."""
    from playwright.sync_api import expect

    page.goto(study_url)
    token: str = page.url.rsplit("/", 1)[-1]
    consent_and_read_the_instructions(page)
    page.click("#start")
    drive_to_the_water_twice(page)
    expect(page.locator("#overlay-title")).to_have_text("Practice training", timeout=10_000)
    page.click("#start")
    return token
