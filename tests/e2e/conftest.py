"""A real server process with one short study, and Debian's Chromium, for browser tests."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from agent.config import LearnerConfig
from agent.engine import RunSpec, StopRule
from agent.gridworld import TaskSpec
from agent.presets import ConditionSpec
from app.experiments import create_experiment
from app.main import prepare_database
from app.settings import Settings
from tests.live_server import live_server

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking"]
TRAINING_STEPS = 16
# a lap of the driving practice's Loop-Maze, from the start to the water
ARROWS = ["ArrowLeft"] * 4 + ["ArrowDown"] * 5 + ["ArrowRight"] * 5 + ["ArrowUp"] * 5


@dataclass(frozen=True)
class StudyServer:
    base: str
    """The server's http://127.0.0.1:PORT."""
    database_url: str


@pytest.fixture
def server(tmp_path: Path) -> Iterator[StudyServer]:
    """A study "e2e" of one short condition (16 training steps at 250 ms a step)."""
    url = f"sqlite:///{tmp_path / 'e2e.db'}"
    db = prepare_database(Settings(database_url=url))
    with db.transaction() as session:
        create_experiment(
            session,
            "e2e",
            [
                ConditionSpec(
                    "vi-0.99",
                    RunSpec(TaskSpec(), LearnerConfig(gamma=0.99), StopRule(TRAINING_STEPS, 10)),
                )
            ],
            name="Browser test",
            completion_code="E2E-OK",
        )
    db.dispose()
    with live_server(url, step_ms="250", practice_steps="6", secret_key="e2e") as base:
        yield StudyServer(base, url)


def launch(playwright: Any) -> Any:
    """Debian's Chromium, headless (no browser is downloaded at run time)."""
    return playwright.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)


def drive_to_the_water_twice(page: Any, wait_between_ms: int = 140) -> None:
    """The driving practice, as a participant drives it (the page ignores moves closer than
    120 ms)."""
    for _ in range(2):
        for key in ARROWS:
            page.keyboard.press(key)
            page.wait_for_timeout(wait_between_ms)
