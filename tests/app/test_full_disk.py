"""A full disk: the SQLite database lies on a filesystem of a few megabytes (a tmpfs the test
mounts), which fills up while bots train. They are told "saving" at most; the server keeps
answering, and its log and admin page say why; once space is freed every session goes on and
completes, and nothing acknowledged is lost."""

from __future__ import annotations

import asyncio
import threading
import time

import httpx
import pytest
from prometheus_client.parser import text_string_to_metric_families

from app.main import prepare_database
from app.settings import Settings
from kermitbot.clients.bots import BotResult, run_bots
from kermitbot.harness.live_server import free_port, start_server, stop_server, wait_for_port
from kermitbot.harness.small_disk import small_disk
from kermitbot.study.experiments import create_experiment

from .factories import short_conditions
from .log_checks import assert_nothing_lost

BOTS, STEPS = 4, 200
PASSWORD = "full disk test password"


def failed_writes(http: httpx.Client) -> float:
    families = text_string_to_metric_families(http.get("/metrics").text)
    return sum(
        s.value
        for f in families
        if f.name == "kermitbot_write_failures"
        for s in f.samples
        if s.name.endswith("_total")
    )


@pytest.mark.hosts
@pytest.mark.slow
@pytest.mark.timeout(300)
def test_a_full_disk_pauses_saving_and_the_study_goes_on_when_space_is_freed() -> None:
    with small_disk(megabytes=16) as disk:
        url = f"sqlite:///{disk.folder / 'study.db'}"
        db = prepare_database(Settings(database_url=url, admin_password=PASSWORD))
        with db.transaction() as session:
            create_experiment(
                session,
                "disk",
                short_conditions(max_steps=STEPS),
                name="Disk",
                completion_code="OK",
            )
        port = free_port()
        server = start_server(
            url,
            port,
            step_ms="100",
            practice_steps="5",
            admin_password=PASSWORD,
            metrics_allow="127.0.0.1",
        )
        results: list[BotResult] = []
        try:
            wait_for_port(server, port)
            base = f"http://127.0.0.1:{port}"
            bots = threading.Thread(
                target=lambda: results.extend(
                    asyncio.run(run_bots(base, "disk", BOTS, seed=4, stagger_s=0.2))
                )
            )
            with httpx.Client(base_url=base) as http:
                login = {"username": "admin", "password": PASSWORD}
                assert http.post("/admin/login", data=login).status_code == 303
                bots.start()
                time.sleep(5.0)  # all are in training
                disk.fill()
                deadline = time.monotonic() + 60
                while failed_writes(http) == 0:  # once the write-ahead log must grow
                    assert time.monotonic() < deadline, "the full disk was never felt"
                    time.sleep(0.2)
                time.sleep(2.0)
                # the server keeps answering, and says why
                assert http.get("/healthz").json() == {"status": "ok"}
                during = http.get("/admin").text
                assert bots.is_alive()
                disk.free()
                bots.join(timeout=180)
                assert not bots.is_alive()
                after = http.get("/admin").text
        finally:
            printed = stop_server(server)
        assert "Database writes have been failing since" in during
        assert "database or disk is full" in during
        assert "Database writes failed from" in after
        assert "database writes are failing (database or disk is full)" in printed
        assert [r.error for r in results] == [None] * BOTS, printed[-3000:]
        assert all(r.completed and r.code == "OK" for r in results)
        told = set().union(*(r.told for r in results))
        assert told == {"saving"}, told
        with db.session() as session:
            for result in results:
                assert_nothing_lost(session, result, training_steps=STEPS)
        db.dispose()
