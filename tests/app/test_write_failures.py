"""A report whose write fails is neither acknowledged nor forgotten: sent again, it is stored
once and given to the learner once (as after a disk-full or lock-timeout moment)."""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import Connection, select
from sqlalchemy.exc import OperationalError
from starlette.websockets import WebSocketDisconnect

from agent.engine import LearnerEngine
from app.live.manager import SessionManager
from app.live.protocol import FINAL_CLOSE_CODES, CloseCode
from app.live.recorder import DriverStatements, Rows
from app.live.runs import PRESS_INSERT, SHOWN_UPDATE, STEP_INSERT, rebuild
from app.main import create_app
from kermitbot.study.models import Credit, Press, Run, Step
from tests.app.live_helpers import T0, in_training, start
from tests.app.settings_for_tests import make_settings

from .factories import participant, services
from .log_checks import replayed_credits, stored_credits

SEQ = 1000  # after the practice's presses


class FailingWrites:
    """While ``on``, every write that includes one of ``statements`` fails (by default a
    press or a "shown" report)."""

    def __init__(
        self,
        monkeypatch: pytest.MonkeyPatch,
        statements: Sequence[object] = (PRESS_INSERT, SHOWN_UPDATE),
    ) -> None:
        self.on = False
        self.failed = 0
        original = DriverStatements.execute

        def execute(
            driver: DriverStatements,
            connection: Connection,
            batches: list[tuple[Rows, list[dict[str, Any]]]],
        ) -> None:
            if self.on and any(rows.statement in statements and p for rows, p in batches):
                self.failed += 1
                raise OperationalError("injected", {}, Exception("database or disk is full"))
            original(driver, connection, batches)

        monkeypatch.setattr(DriverStatements, "execute", execute)


def test_a_failed_press_or_report_is_stored_once_when_sent_again(
    database_url: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    failing = FailingWrites(monkeypatch)
    with in_training(database_url, steps=4) as (client, token, ws, trainer):
        press = {"type": "press", "value": 1, "key": "/", "phase": "training"}
        assert trainer.until("step")["step"] == 0
        ws.send_json({"type": "shown", "step": 0, "t": T0, "phase": "training"})
        assert trainer.until("step")["step"] == 1
        failing.on = True
        shown = {"type": "shown", "step": 1, "t": T0 + 0.8, "phase": "training"}
        ws.send_json(shown)
        assert trainer.until("error")["code"] == "saving"
        ws.send_json({**press, "seq": SEQ, "t": T0 + 1.0, "step": 1})
        assert trainer.until("error")["code"] == "saving"
        assert failing.failed >= 2 and SEQ not in trainer.inbox.acked
        failing.on = False
        # the page's outbox sends both again (after a reconnection; here on the same socket)
        ws.send_json(shown)
        ws.send_json({**press, "seq": SEQ, "t": T0 + 1.0, "step": 1})
        while SEQ not in trainer.inbox.acked:
            trainer.receive()
        ws.send_json({**press, "seq": SEQ, "t": T0 + 1.0, "step": 1})  # and once more
        trainer.answer_stop = True
        trainer.until("run_end")
        with services(client).db.session() as session:
            p = participant(session, token)
            run = session.scalar(
                select(Run).where(Run.participant_id == p.id, Run.phase == "training")
            )
            assert run is not None
            presses = session.scalars(select(Press).where(Press.run_id == run.id)).all()
            assert [(f.seq, f.ordinal is not None) for f in presses] == [(SEQ, True)]
            rows = session.execute(select(Step.index, Step.shown_time).where(Step.run_id == run.id))
            shown_times = {index: t for index, t in rows}
            assert shown_times[1] == T0 + 0.8
            credits = session.scalars(select(Credit).where(Credit.run_id == run.id)).all()
            # given to the learner once: one share per step, summing to the whole press
            assert len({c.step_index for c in credits}) == len(credits)
            assert sum(c.share for c in credits) == pytest.approx(1.0)
            assert replayed_credits(session, run) == stored_credits(session, run)
            opened = rebuild(session, run)
            assert isinstance(opened.engine, LearnerEngine)
            opened.engine.end(run.end_participant_time)
            assert run.final_snapshot is not None
            assert opened.engine.snapshot()["weights"] == run.final_snapshot["weights"]


def test_a_step_whose_write_fails_is_written_again_and_the_run_goes_on(
    database_url: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    failing = FailingWrites(monkeypatch, (STEP_INSERT,))
    with in_training(database_url, steps=6) as (client, token, _, trainer):
        assert trainer.until("step")["step"] == 0
        failing.on = True
        assert trainer.until("error")["code"] == "saving"  # told once, not per attempt
        time.sleep(1.0)  # attempts at +0.25, +0.75 s fail meanwhile
        assert failing.failed >= 2
        failing.on = False
        received = []
        trainer.answer_stop = True
        while (message := trainer.receive())["type"] != "run_end":
            if message["type"] == "step":
                received.append(message["step"])
        assert received == [1, 2, 3, 4, 5]  # the step kept, sent once written, then the rest
        assert [e["code"] for e in trainer.errors] == ["saving"]
        with services(client).db.session() as session:
            p = participant(session, token)
            run = session.scalar(
                select(Run).where(Run.participant_id == p.id, Run.phase == "training")
            )
            assert run is not None and run.end_reason == "steps" and run.steps == 6
            indexes = session.scalars(select(Step.index).where(Step.run_id == run.id))
            assert sorted(indexes) == list(range(6))
            opened = rebuild(session, run)
            assert isinstance(opened.engine, LearnerEngine)
            opened.engine.end(run.end_participant_time)
            assert run.final_snapshot is not None
            assert opened.engine.snapshot()["weights"] == run.final_snapshot["weights"]


def test_a_session_the_database_cannot_open_now_is_tried_again_by_the_page(
    database_url: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    away = OperationalError("injected", {}, Exception("connection refused"))

    async def session_for(*_: object) -> None:
        raise away

    with TestClient(create_app(make_settings(database_url))) as client:
        token = start(client)
        monkeypatch.setattr(SessionManager, "session_for", session_for)
        with client.websocket_connect(f"/ws/{token}") as ws:
            assert ws.receive_json()["code"] == "saving"
            with pytest.raises(WebSocketDisconnect) as closed:
                ws.receive_json()
        # a close code after which the page reconnects by itself (not a final one)
        assert closed.value.code == CloseCode.TRY_AGAIN
        assert CloseCode.TRY_AGAIN not in FINAL_CLOSE_CODES
        monkeypatch.undo()
        with client.websocket_connect(f"/ws/{token}") as ws:
            assert ws.receive_json()["type"] == "hello"
