"""PostgreSQL restarted mid-study: bots train on a real server whose database (a cluster of
the test's own, never the machine's service) is stopped fast, and later crashed (immediate),
each time for a few seconds. The bots are told "saving" at most; every session resumes and
completes; nothing acknowledged is lost and the learners equal replays of the logs; the admin
page says what happened."""

from __future__ import annotations

import asyncio
import re
import threading
import time

import httpx
import pytest

from app.main import prepare_database
from app.settings import Settings
from kermitbot.clients.bots import BotResult, run_bots
from kermitbot.harness.live_server import free_port, start_server, stop_server, wait_for_port
from kermitbot.harness.postgres_cluster import temporary_cluster
from kermitbot.study.experiments import create_experiment

from .factories import short_conditions
from .log_checks import assert_nothing_lost

BOTS, STEPS = 4, 200
PASSWORD = "restart test password"
TOLD_AT_MOST = {"saving"}
"""What a participant may be told while the database restarts (the page shows "Saving…")."""


@pytest.mark.hosts
@pytest.mark.slow
@pytest.mark.timeout(300)
def test_sessions_go_on_through_fast_and_immediate_restarts_of_postgresql() -> None:
    with temporary_cluster(free_port()) as cluster:
        settings = Settings(database_url=cluster.url, admin_password=PASSWORD)
        db = prepare_database(settings)
        with db.transaction() as session:
            create_experiment(
                session,
                "restart",
                short_conditions(max_steps=STEPS),
                name="Restart",
                completion_code="OK",
            )
        port = free_port()
        server = start_server(
            cluster.url, port, step_ms="100", practice_steps="5", admin_password=PASSWORD
        )
        results: list[BotResult] = []
        try:
            wait_for_port(server, port)
            base = f"http://127.0.0.1:{port}"
            bots = threading.Thread(
                target=lambda: results.extend(
                    asyncio.run(run_bots(base, "restart", BOTS, seed=3, stagger_s=0.2))
                )
            )
            bots.start()
            time.sleep(5.0)  # all are in training (5 practice steps, then 200 at 100 ms)
            cluster.outage("fast", 2.0)
            time.sleep(4.0)
            cluster.outage("immediate", 2.0)
            bots.join(timeout=180)
            assert not bots.is_alive()
            with httpx.Client(base_url=base) as admin:
                login = {"username": "admin", "password": PASSWORD}
                assert admin.post("/admin/login", data=login).status_code == 303
                page = admin.get("/admin").text
        finally:
            printed = stop_server(server)
        assert [r.error for r in results] == [None] * BOTS, printed[-3000:]
        assert all(r.completed and r.code == "OK" for r in results)
        told = set().union(*(r.told for r in results))
        assert told <= TOLD_AT_MOST, told
        assert "saving" in told  # the outages fell in training, and were felt
        banner = re.search(r'id="database-writes".*?</p>', page, re.S)
        assert banner is not None and "Database writes failed from" in banner.group(0)
        assert "database writes are failing" in printed  # and the log says why
        with db.session() as session:
            for result in results:
                assert_nothing_lost(session, result, training_steps=STEPS)
        db.dispose()
