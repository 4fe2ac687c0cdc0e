"""``kermitbot bots`` against a real server: whole journeys, replayable logs."""

from __future__ import annotations

import asyncio
import json

from sqlalchemy import select

from agent.engine import LearnerEngine
from app.live.runs import rebuild
from app.main import prepare_database
from app.settings import Settings
from kermitbot.clients import protocol as client
from kermitbot.clients.bots import Bot, run_bots
from kermitbot.harness.live_server import live_server
from kermitbot.study.experiments import create_experiment
from kermitbot.study.models import Participant, Run, SessionEvent
from tests.app.factories import short_conditions


def test_bots_complete_the_study_and_their_runs_replay(sqlite_url: str) -> None:
    db = prepare_database(Settings(database_url=sqlite_url))
    with db.transaction() as session:
        create_experiment(
            session, "bots", short_conditions(max_steps=25), name="Bots", completion_code="BOTS"
        )
    with live_server(sqlite_url, step_ms="60", practice_steps="5") as base:
        results = asyncio.run(run_bots(base, "bots", 3, seed=2))
    assert [r.error for r in results] == [None, None, None]
    assert all(r.completed and r.code == "BOTS" for r in results)
    assert all(r.steps == {"practice": 5, "training": 25} for r in results)
    with db.session() as session:
        participants = session.scalars(select(Participant)).all()
        assert len(participants) == 3 and all(p.stage == "complete" for p in participants)
        assert {p.prolific_pid for p in participants} == {"bot-2-0", "bot-2-1", "bot-2-2"}
        errors = session.scalars(
            select(SessionEvent.detail).where(SessionEvent.kind == "protocol-error")
        ).all()
        assert errors == []
        for run in session.scalars(select(Run).where(Run.phase == "training")).all():
            opened = rebuild(session, run)
            assert isinstance(opened.engine, LearnerEngine)
            opened.engine.end(run.end_participant_time)
            assert run.final_snapshot is not None
            assert opened.engine.learner.snapshot()["weights"] == run.final_snapshot["weights"]
    db.dispose()


class RecordingSocket:
    """Stands in for a websocket: keeps what is sent on it."""

    def __init__(self) -> None:
        self.sent: list[dict[str, object]] = []

    async def send(self, text: str) -> None:
        self.sent.append(json.loads(text))


def test_a_bot_sends_nothing_ahead_of_what_it_is_resending() -> None:
    """As the page does: reports made while older ones are being resent go behind them, and
    nothing goes before the connection's hello has started the resending."""

    async def scenario() -> list[object]:
        bot = Bot("http://127.0.0.1:1", "s", 0, "crowd", seed=1)
        bot.phase = "training"
        socket = RecordingSocket()
        bot.ws = socket
        for seq in (1, 2, 3):  # unacknowledged when the last connection went down
            bot.outbox.put(client.press(seq, 1, 100.0 + seq, 0, "training"))
        await bot.send_reliably(client.press(4, 1, 104.0, 0, "training"))
        assert socket.sent == []  # not before the hello
        bot.synced = True
        bot.queue_resends(bot.outbox.waiting_keys())
        await bot.send_reliably(client.shown(0, 104.5, "training", clock=104.6))
        while bot.draining is not None:
            await asyncio.sleep(0.01)
        return [m.get("seq", m["type"]) for m in socket.sent]

    assert asyncio.run(scenario()) == [1, 2, 3, 4, "shown"]
