"""Debian's Chromium driven by Playwright, as most browser tests and the screenshots drive it;
the participant's way through the study is :mod:`kermitbot.harness.journeys`', written once
for every engine, here on a Playwright page."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from kermitbot.harness import journeys
from kermitbot.harness.engines import CHROMIUM, CHROMIUM_ARGS, PlaywrightPage
from kermitbot.harness.journeys import ARROWS

__all__ = [
    "ARROWS",
    "CHROMIUM",
    "CHROMIUM_ARGS",
    "begin_practice_training",
    "consent_and_read_the_instructions",
    "drive_to_the_water_twice",
    "launch",
    "wait_until",
    "watched_page",
]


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
    journeys.consent_and_read_the_instructions(PlaywrightPage(page))


def drive_to_the_water_twice(page: Any, wait_between_ms: int = 140) -> None:
    """The driving practice, as a participant drives it."""
    journeys.drive_to_the_water_twice(PlaywrightPage(page), wait_between_ms)


def begin_practice_training(page: Any, study_url: str) -> str:
    """From a participant's study link to a running practice training, as a participant who
    consents, reads on and drives to the water twice; returns the participant's token."""
    return journeys.begin_practice_training(PlaywrightPage(page), study_url)
