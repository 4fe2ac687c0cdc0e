"""The browser tests' study: a real server process with one short study."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from agent.config import LearnerConfig
from agent.engine import RunSpec, StopRule
from agent.gridworld import TaskSpec
from agent.presets import ConditionSpec
from app.main import prepare_database
from app.settings import Settings
from kermitbot.harness.live_server import live_server
from kermitbot.study.experiments import create_experiment

TRAINING_STEPS = 16


@dataclass(frozen=True)
class StudyServer:
    base: str
    """The server's http://127.0.0.1:PORT."""
    database_url: str


@contextmanager
def study_server(tmp_path: Path) -> Iterator[StudyServer]:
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
