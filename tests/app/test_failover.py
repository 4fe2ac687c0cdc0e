"""Failover: two server processes share one PostgreSQL database behind one address.

Bots take part through a proxy that sends every connection to the first server; that server
is killed with SIGKILL mid-run. The bots reconnect by themselves, the proxy sends them to the
second server, which takes each session over once the dead one's lease lapses and resumes it
from the log. Nothing acknowledged is lost, every step is taken once, and the final learners
equal replays of the logs.
"""

from __future__ import annotations

import asyncio
import threading
import time

import pytest
from sqlalchemy import select

from app.main import prepare_database
from app.settings import Settings
from kermitbot.clients.bots import BotResult, run_bots
from kermitbot.harness.live_server import free_port, start_server, stop_server, wait_for_port
from kermitbot.harness.tcp_proxy import tcp_proxy
from kermitbot.study.experiments import create_experiment
from kermitbot.study.models import Participant, SessionEvent, SessionLease

from .factories import short_conditions
from .log_checks import assert_nothing_lost

LEASE_TTL_S = 2.0


@pytest.mark.postgres
@pytest.mark.slow
def test_participants_resume_on_the_other_server_when_one_dies(postgres_url: str) -> None:
    db = prepare_database(Settings(database_url=postgres_url))
    with db.transaction() as session:
        create_experiment(
            session, "failover", short_conditions(max_steps=80), name="Fail", completion_code="OK"
        )
    env = {"step_ms": "60", "practice_steps": "5", "lease_ttl_s": str(LEASE_TTL_S)}
    ports = [free_port(), free_port()]
    servers = [start_server(postgres_url, port, **env) for port in ports]
    for server, port in zip(servers, ports, strict=True):
        wait_for_port(server, port)
    results: list[BotResult] = []
    try:
        with tcp_proxy(ports) as proxy:
            base = f"http://127.0.0.1:{proxy.port}"
            bots = threading.Thread(
                target=lambda: results.extend(
                    asyncio.run(
                        run_bots(base, "failover", 4, seed=5, stagger_s=0.3, reconnect_for=60)
                    )
                )
            )
            bots.start()
            time.sleep(4.0)  # all four are in training on the first server
            assert bots.is_alive()
            servers[0].kill()  # SIGKILL: no shutdown, leases not released
            killed_at = time.monotonic()
            bots.join(timeout=180)
            assert not bots.is_alive()
            assert ports[1] in proxy.routed
    finally:
        for server in servers:
            stop_server(server)
    assert [r.error for r in results] == [None] * 4
    assert all(r.completed and r.code == "OK" for r in results)
    assert all(r.reconnects >= 1 for r in results)
    assert time.monotonic() - killed_at > LEASE_TTL_S
    with db.session() as session:
        for result in results:
            assert_nothing_lost(session, result, training_steps=80)
            participant = session.scalar(
                select(Participant).where(Participant.token == result.token)
            )
            assert participant is not None
            lease = session.get(SessionLease, participant.id)
            # taken over once by the second server (epoch 2), released when training ended
            assert lease is not None and lease.epoch == 2 and lease.expires_at == 0.0
            kinds = session.scalars(
                select(SessionEvent.kind).where(SessionEvent.participant_id == participant.id)
            ).all()
            assert kinds.count("connect") >= 2  # once on each server
    db.dispose()
