"""The browser tests' study: a real server process with one short study."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sqlalchemy import select

from agent.config import LearnerConfig
from agent.engine import RunSpec, StopRule
from agent.gridworld import TaskSpec
from agent.presets import ConditionSpec
from app.main import prepare_database
from app.settings import Settings
from kermitbot.harness.live_server import live_server
from kermitbot.study.database import Database
from kermitbot.study.experiments import create_experiment
from kermitbot.study.models import Participant, Run, Step

TRAINING_STEPS = 16


@dataclass(frozen=True)
class StudyServer:
    base: str
    """The server's http://127.0.0.1:PORT."""
    database_url: str


ADMIN_PASSWORD = "e2e admin password"
"""The password of the study server's admin account ``admin``."""


@contextmanager
def study_server(tmp_path: Path) -> Iterator[StudyServer]:
    """A study "e2e" of one short condition (16 training steps at 250 ms a step), and an admin
    account."""
    url = f"sqlite:///{tmp_path / 'e2e.db'}"
    db = prepare_database(Settings(database_url=url, admin_password=ADMIN_PASSWORD))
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


def practice_steps(database_url: str, token: str, *columns: Any) -> list[tuple[Any, ...]]:
    """``columns`` of each step of the participant's practice run, as stored."""
    return run_steps(database_url, token, "practice", *columns)


def training_steps(database_url: str, token: str, *columns: Any) -> list[tuple[Any, ...]]:
    """``columns`` of each step of the participant's training run, as stored."""
    return run_steps(database_url, token, "training", *columns)


def run_steps(database_url: str, token: str, phase: str, *columns: Any) -> list[tuple[Any, ...]]:
    db = Database(database_url)
    try:
        with db.session() as session:
            participant = session.scalar(select(Participant).where(Participant.token == token))
            assert participant is not None
            run = session.scalar(
                select(Run).where(Run.participant_id == participant.id, Run.phase == phase)
            )
            assert run is not None
            rows = session.execute(
                select(*columns).where(Step.run_id == run.id).order_by(Step.index)
            ).all()
            return [tuple(row) for row in rows]
    finally:
        db.dispose()
