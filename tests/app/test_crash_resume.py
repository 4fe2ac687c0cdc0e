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

from app.main import prepare_database
from app.settings import Settings
from kermitbot.clients.bots import BotResult, run_bots
from kermitbot.harness.live_server import free_port, start_server, stop_server, wait_for_port
from kermitbot.study.experiments import create_experiment

from .factories import short_conditions
from .log_checks import assert_nothing_lost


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
            assert_nothing_lost(session, result, training_steps=80)
    db.dispose()


@pytest.mark.slow
def test_a_restarted_server_serves_its_participants_at_once(sqlite_url: str) -> None:
    """After a crash, the process restarted on the same port takes its predecessor's leases
    at once: the participant is not kept waiting the lease's time (60 s here)."""
    import httpx
    import websockets

    prepare_database(Settings(database_url=sqlite_url)).dispose()
    port = free_port()
    base = f"http://127.0.0.1:{port}"
    server = start_server(sqlite_url, port, lease_ttl_s="60")
    wait_for_port(server, port)
    try:
        with httpx.Client(base_url=base) as http:
            entered = http.get("/study/demo", params={"PROLIFIC_PID": "restart"})
            token = entered.headers["location"].rsplit("/", 1)[-1]
            http.post(f"/p/{token}/consent", data={"agree": "yes"})
            http.post(f"/p/{token}/instructions")
        url = f"ws://127.0.0.1:{port}/ws/{token}"

        async def first_message() -> str:
            async with websockets.connect(url) as ws:
                return str(await asyncio.wait_for(ws.recv(), 10))

        assert '"hello"' in asyncio.run(first_message())  # the lease is this process's
        server.kill()
        stop_server(server)
        server = start_server(sqlite_url, port, lease_ttl_s="60")
        wait_for_port(server, port)
        started = time.monotonic()
        again = asyncio.run(first_message())
        assert '"hello"' in again, again  # not "elsewhere", retry in 60 s
        assert time.monotonic() - started < 5
    finally:
        stop_server(server)
