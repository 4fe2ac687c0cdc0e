"""SIGKILL the server at random moments while bots take part; restart it on the same address.

Every event acknowledged to a client must be in the database; every participant resumes at
the step where the run stopped, with the learner rebuilt from the log, and finishes; the
final learner equals a fresh replay of the whole log.
"""

from __future__ import annotations

import asyncio
import random
import subprocess
import threading
import time

import pytest
from sqlalchemy import select

from agent.engine import SessionEngine
from app.bots import BotResult, run_bots
from app.db.models import Feedback, Participant, Run, Step
from app.experiments import create_experiment
from app.main import prepare_database
from app.runs import rebuild
from app.settings import Settings
from tests.live_server import free_port, start_server, stop_server, wait_for_port

from .factories import short_conditions


def restartable_server(url: str, port: int) -> subprocess.Popen[bytes]:
    process = start_server(url, port, step_ms="60", practice_steps="5")
    wait_for_port(process, port)
    return process


@pytest.mark.slow
def test_sigkill_at_random_moments_loses_nothing_acknowledged(sqlite_url: str) -> None:
    db = prepare_database(Settings(database_url=sqlite_url))
    with db.transaction() as session:
        create_experiment(
            session, "crash", short_conditions(max_steps=80), name="Crash", completion_code="OK"
        )
    port = free_port()
    base = f"http://127.0.0.1:{port}"
    server = restartable_server(sqlite_url, port)
    results: list[BotResult] = []
    bots = threading.Thread(
        target=lambda: results.extend(
            asyncio.run(run_bots(base, "crash", 4, seed=3, stagger_s=0.3, reconnect_for=60))
        )
    )
    bots.start()
    rng = random.Random(11)
    kills = 0
    try:
        while bots.is_alive() and kills < 4:
            time.sleep(rng.uniform(1.5, 4.0))
            server.kill()  # SIGKILL: no shutdown, no flush
            stop_server(server)
            kills += 1
            server = restartable_server(sqlite_url, port)
        bots.join(timeout=180)
    finally:
        stop_server(server)
    assert kills >= 2
    assert [r.error for r in results] == [None] * 4
    assert all(r.completed and r.code == "OK" for r in results)
    assert sum(r.reconnects for r in results) >= kills

    with db.session() as session:
        for result in results:
            participant = session.scalar(
                select(Participant).where(Participant.token == result.token)
            )
            assert participant is not None and participant.stage == "complete"
            runs = {
                r.phase: r
                for r in session.scalars(select(Run).where(Run.participant_id == participant.id))
            }
            stored_presses = {
                f.seq
                for f in session.scalars(
                    select(Feedback).where(Feedback.run_id.in_([r.id for r in runs.values()]))
                )
            }
            shown = {
                (phase, s.index)
                for phase, run in runs.items()
                for s in session.scalars(
                    select(Step).where(Step.run_id == run.id, Step.shown_time.is_not(None))
                )
            }
            for key in result.acknowledged:  # nothing acknowledged is missing
                kind, *rest = key.split(":")
                if kind == "feedback":
                    assert int(rest[0]) in stored_presses, key
                else:
                    assert (rest[0], int(rest[1])) in shown, key
            training = runs["training"]
            indexes = session.scalars(
                select(Step.index).where(Step.run_id == training.id).order_by(Step.index)
            ).all()
            assert list(indexes) == list(range(80)) and training.end_reason == "steps"
            opened = rebuild(session, training)
            assert isinstance(opened.engine, SessionEngine)
            opened.engine.end(training.end_participant_time)
            assert training.final_snapshot is not None
            assert opened.engine.learner.snapshot()["weights"] == training.final_snapshot["weights"]
            assert opened.engine.learner.snapshot()["planner"] == training.final_snapshot["planner"]
    db.dispose()
