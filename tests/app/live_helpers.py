"""Helpers of the live tests: a participant ready to drive, one announced to train, and
waiting for an event to be recorded."""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager

from fastapi.testclient import TestClient
from sqlalchemy import func, select
from starlette.testclient import WebSocketTestSession

from agent.config import LearnerConfig
from agent.engine import RunSpec, StopRule
from agent.gridworld import TaskSpec
from agent.presets import ConditionSpec
from app.main import create_app
from kermitbot.study.models import SessionEvent
from tests.app.factories import (
    create_short_experiment,
    enter,
    services,
    start_in_one_condition,
    to_control,
)
from tests.app.settings_for_tests import make_settings
from tests.app.ws_driver import Trainer


def start(client: TestClient, pid: str = "p1", max_steps: int = 12) -> str:
    create_short_experiment(client, max_steps=max_steps)
    token = enter(client, "short", PROLIFIC_PID=pid, STUDY_ID="s", SESSION_ID="x")
    to_control(client, token)
    return token


def training_steps_taken(client: TestClient) -> int:
    """The live engine's own count of training steps (the log's writer may still be storing
    the last ones, so the stored count can lag behind it)."""
    (session,) = services(client).sessions.sessions.values()
    assert session.run is not None and session.run.phase == "training"
    return session.run.engine.steps


def wait_for_event(client: TestClient, kind: str, timeout: float = 5.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        with services(client).db.session() as db:
            if db.scalar(
                select(func.count()).select_from(SessionEvent).where(SessionEvent.kind == kind)
            ):
                return
        time.sleep(0.02)
    raise AssertionError(f"no {kind!r} event recorded")


T0 = 1_700_000_000.0


@contextmanager
def in_training(
    database_url: str, steps: int = 6, **settings: object
) -> Iterator[tuple[TestClient, str, WebSocketTestSession, Trainer]]:
    """A participant whose training (``steps`` steps, 200 ms apart) is announced, not begun."""
    condition = ConditionSpec("vi", RunSpec(TaskSpec(), LearnerConfig(), StopRule(steps, None)))
    options: dict[str, object] = {"step_ms": 200, "episode_end_pause_ms": 250, **settings}
    with TestClient(create_app(make_settings(database_url, **options))) as client:
        token = start_in_one_condition(client, "clock", condition)
        with client.websocket_connect(f"/ws/{token}") as ws:
            trainer = Trainer(ws)
            trainer.drive_control()
            trainer.train()  # practice
            trainer.answer_stop = False
            assert trainer.until("hello")["phase"] == "training"
            ws.send_json({"type": "ready"})
            yield client, token, ws, trainer
