"""The server's knowledge of the participant's clock: steps finish on times the page reported,
never on a guess, and a run ends when the page says it stopped (or after a bounded wait)."""

from __future__ import annotations

import time

from fastapi.testclient import TestClient
from sqlalchemy import select
from starlette.testclient import WebSocketTestSession

from app.live.protocol import CLOCK_GUARD_S
from kermitbot.clients import protocol
from kermitbot.study.models import Credit, Press, Run, SessionEvent, Step
from tests.app.live_helpers import T0, in_training

from .factories import participant, services
from .ws_driver import Trainer


def training_run(client: TestClient, token: str) -> Run:
    with services(client).db.session() as session:
        p = participant(session, token)
        run = session.scalar(select(Run).where(Run.participant_id == p.id, Run.phase == "training"))
        assert run is not None
        session.expunge(run)
        return run


def event_kinds(client: TestClient) -> list[str]:
    with services(client).db.session() as session:
        return list(session.scalars(select(SessionEvent.kind).order_by(SessionEvent.id)))


def run_to_step_five_and_stop(
    client: TestClient, token: str, ws: WebSocketTestSession, trainer: Trainer
) -> Run:
    """Let the run go on to step 5 without another report, answer its ``stop``, and return
    the training run once it has ended."""
    while trainer.until("step")["step"] < 5:
        pass
    trainer.until("stop")
    ws.send_json({"type": "stopped", "t": T0 + 9.0, "phase": "training"})
    trainer.until("run_end")
    return training_run(client, token)


def test_steps_finish_on_a_clock_report_and_never_on_a_guess(database_url: str) -> None:
    """Step 0 (drawn at T0, step 1 at T0 + 0.8) can finish once the page vouches for
    T0 + 1.2; a clock report saying T0 + 1.25 lets the next step choice learn from it."""
    with in_training(database_url) as (client, token, ws, trainer):
        assert trainer.until("step")["step"] == 0
        ws.send_json({"type": "shown", "step": 0, "t": T0, "phase": "training"})
        assert trainer.until("step")["step"] == 1
        ws.send_json({"type": "shown", "step": 1, "t": T0 + 0.8, "phase": "training"})
        press = {"type": "press", "seq": 1, "value": 1, "key": "/", "step": 1}
        ws.send_json({**press, "t": T0 + 1.0, "phase": "training"})
        ws.send_json({"type": "clock", "t": T0 + 1.25, "phase": "training"})
        # no further report: the server must not move the clock on by itself
        run = run_to_step_five_and_stop(client, token, ws, trainer)
        with services(client).db.session() as session:
            steps = session.scalars(select(Step).where(Step.run_id == run.id).order_by(Step.index))
            nows = [s.participant_now for s in steps]
            credits = session.scalars(select(Credit).where(Credit.run_id == run.id))
            shares = {c.step_index: c.share for c in credits}
    assert set(nows) <= {None, T0, T0 + 0.8, T0 + 1.0, T0 + 1.25}, nows  # only times reported
    assert nows[-1] == T0 + 1.25  # the clock report was evidence
    assert nows == sorted(nows, key=lambda t: -1 if t is None else t)
    # by hand: the press at T0 + 1.0 reacts to [T0 + 0.6, T0 + 0.85]: 0.2 s of step 0, 0.05 s
    # of step 1 (of 0.25 s)
    assert shares.keys() == {0, 1}
    assert abs(shares[0] - 0.8) < 1e-6 and abs(shares[1] - 0.2) < 1e-6


def test_a_shown_report_held_past_the_credit_window_carries_the_clock(database_url: str) -> None:
    """As the page sends it (protocol 3): step 1's report, sent once its credit window has
    passed, says when it was drawn (T0 + 0.8) and vouches for the clock (T0 + 1.25), so step 0
    finishes on it alone; its stored server time leaves out the page's hold of 0.47 s."""
    with in_training(database_url) as (client, token, ws, trainer):
        assert trainer.until("step")["step"] == 0
        ws.send_json(protocol.shown(0, T0, "training", clock=T0 + 0.4))
        assert trainer.until("step")["step"] == 1
        sent = time.time()
        ws.send_json(protocol.shown(1, T0 + 0.8, "training", clock=T0 + 1.25))
        while ("training", 1) not in trainer.inbox.shown_acked:
            trainer.receive()
        acknowledged = time.time()
        run = run_to_step_five_and_stop(client, token, ws, trainer)
        with services(client).db.session() as session:
            steps = session.scalars(select(Step).where(Step.run_id == run.id).order_by(Step.index))
            stored = [(s.participant_now, s.shown_time, s.shown_server_time) for s in steps]
    nows = [now for now, _, _ in stored]
    assert set(nows) <= {None, T0, T0 + 0.4, T0 + 0.8, T0 + 1.25}, nows
    assert nows[-1] == T0 + 1.25
    assert [shown for _, shown, _ in stored[:2]] == [T0, T0 + 0.8]
    hold = T0 + 1.25 + CLOCK_GUARD_S - (T0 + 0.8)
    arrived = stored[1][2]
    assert arrived is not None and sent - hold <= arrived <= acknowledged - hold


def test_a_press_between_stop_and_stopped_is_credited_and_the_run_ends_at_stopped(
    database_url: str,
) -> None:
    with in_training(database_url, steps=3) as (client, token, ws, trainer):
        for k in range(3):
            assert trainer.until("step")["step"] == k
            ws.send_json({"type": "shown", "step": k, "t": T0 + 0.8 * k, "phase": "training"})
        assert trainer.until("stop")["phase"] == "training"
        # the trainer celebrates just as the run ends: the press is on the wire meanwhile
        press = {"type": "press", "seq": 1, "value": 1, "key": "/", "step": 2}
        ws.send_json({**press, "t": T0 + 2.3, "phase": "training"})
        ws.send_json({"type": "stopped", "t": T0 + 2.35, "phase": "training"})
        end = trainer.until("run_end")
        assert end["phase"] == "training" and end["reason"] == "steps"
        run = training_run(client, token)
        with services(client).db.session() as session:
            stored = session.scalar(select(Press).where(Press.run_id == run.id))
            assert stored is not None and stored.ordinal is not None  # given to the learner
            credits = session.scalars(select(Credit).where(Credit.run_id == run.id)).all()
        kinds = event_kinds(client)
    assert run.end_participant_time == T0 + 2.35
    # by hand: [T0 + 1.9, T0 + 2.15] ∩ step 1 [T0 + 0.8, T0 + 1.6) is empty; ∩ step 2
    # [T0 + 1.6, T0 + 2.35) is all of it
    assert [(c.press_seq, c.step_index) for c in credits] == [(1, 2)]
    assert abs(credits[0].share - 1.0) < 1e-6
    assert "stop-unconfirmed" not in kinds


def test_a_page_that_never_stops_has_its_run_ended_at_its_last_report(database_url: str) -> None:
    with in_training(database_url, steps=2, stop_wait_s=0.3) as (client, token, ws, trainer):
        for k in range(2):
            assert trainer.until("step")["step"] == k
            ws.send_json({"type": "shown", "step": k, "t": T0 + 0.8 * k, "phase": "training"})
        trainer.until("stop")
        ws.send_json({"type": "clock", "t": T0 + 1.3, "phase": "training"})
        assert trainer.until("run_end")["phase"] == "training"  # after the bounded wait
        run = training_run(client, token)
        kinds = event_kinds(client)
    assert run.end_participant_time == T0 + 1.3
    assert "stop-unconfirmed" in kinds


def test_stop_is_sent_again_after_a_reconnection_until_answered(database_url: str) -> None:
    with in_training(database_url, steps=2) as (client, token, ws, trainer):
        for k in range(2):
            assert trainer.until("step")["step"] == k
            ws.send_json({"type": "shown", "step": k, "t": T0 + 0.8 * k, "phase": "training"})
        trainer.until("stop")
        with client.websocket_connect(f"/ws/{token}") as again:  # the page reconnects
            second = Trainer(again, answer_stop=False)
            assert second.until("hello")["phase"] == "training"
            assert second.until("stop")["phase"] == "training"
            again.send_json({"type": "stopped", "t": T0 + 1.7, "phase": "training"})
            again.send_json({"type": "stopped", "t": T0 + 1.7, "phase": "training"})  # resent
            assert second.until("run_end")["phase"] == "training"
            run = training_run(client, token)
    assert run.end_participant_time == T0 + 1.7
    assert second.errors == []


def test_stopped_before_stop_is_refused_and_ends_nothing(database_url: str) -> None:
    with in_training(database_url, steps=3) as (_, _, ws, trainer):
        assert trainer.until("step")["step"] == 0
        ws.send_json({"type": "stopped", "t": T0, "phase": "training"})
        assert trainer.until("error")["code"] == "out-of-phase"
        assert trainer.until("step")["step"] == 1  # the run goes on
        trainer.answer_stop = True
        assert trainer.until("run_end")["reason"] == "steps"


def test_a_press_stamped_before_a_finished_step_is_recorded_as_late(database_url: str) -> None:
    with in_training(database_url) as (client, _, ws, trainer):
        for k in range(2):
            assert trainer.until("step")["step"] == k
            ws.send_json({"type": "shown", "step": k, "t": T0 + 0.8 * k, "phase": "training"})
        ws.send_json({"type": "clock", "t": T0 + 1.3, "phase": "training"})
        trainer.until("step")  # chosen after the report: step 0 is finished
        trainer.until("step")
        press = {"type": "press", "seq": 1, "value": 1, "key": "/", "step": 0}
        ws.send_json({**press, "t": T0 + 0.5, "phase": "training"})  # a frozen page's press
        while "seq" not in (ack := trainer.until("ack")):
            pass
        assert ack["seq"] == 1
        trainer.answer_stop = True
        trainer.until("run_end")
        assert "late-press" in event_kinds(client)
