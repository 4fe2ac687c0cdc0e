"""Session leases: one process drives a session at a time, on SQLite and PostgreSQL."""

from __future__ import annotations

import threading
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import select
from starlette.websockets import WebSocketDisconnect

from app import leases
from app.live.protocol import CloseCode
from app.main import create_app
from kermitbot.study.database import Database
from kermitbot.study.models import SessionLease, Step
from tests.app.settings_for_tests import make_settings

from .factories import create_short_experiment, enter, participant, services, to_control
from .ws_driver import Trainer

TTL = 10.0
NOW = 1_800_000_000.0


def one_participant(client: TestClient) -> int:
    create_short_experiment(client)
    token = enter(client, "short", PROLIFIC_PID="leased")
    with services(client).db.session() as session:
        return participant(session, token).id


def test_a_lease_is_held_by_one_owner_until_it_lapses_or_is_released(client: TestClient) -> None:
    db = services(client).db
    pid = one_participant(client)
    with db.transaction() as session:
        assert leases.acquire(session, pid, "a", TTL, NOW) == 1
    with db.transaction() as session:
        held = leases.acquire(session, pid, "b", TTL, NOW + TTL - 0.1)
        assert isinstance(held, leases.LeaseHeldError)
        assert held.owner == "a" and held.expires_in == pytest.approx(0.1)
    with db.transaction() as session:  # the owner renews: same epoch, later expiry
        assert leases.acquire(session, pid, "a", TTL, NOW + 5) == 1
        assert leases.renew(session, "a", [pid], TTL, NOW + 9) == {pid}
    with db.transaction() as session:  # unrenewed past its expiry (NOW + 9 + TTL): b takes it
        assert isinstance(leases.acquire(session, pid, "b", TTL, NOW + 9 + TTL - 1), Exception)
        assert leases.acquire(session, pid, "b", TTL, NOW + 9 + TTL) == 2
        assert leases.renew(session, "a", [pid], TTL, NOW + 20) == set()  # a learns it lost
        assert leases.live_owner(session, pid, NOW + 20) == "b"
    with db.transaction() as session:  # a clean stop lets go at once
        leases.release(session, "b")
        assert leases.live_owner(session, pid, NOW + 20) is None
        assert leases.acquire(session, pid, "a", TTL, NOW + 20) == 3


def race(database_url: str, pid: int, now: float, round_: int, contenders: int = 6) -> list[object]:
    """``contenders`` threads, each its own process-like owner and connection, all trying
    to take the lease at the same moment; what each got. Owners are new in every round, so
    each round's winner changes the owner and the epoch."""
    db = Database(database_url)
    barrier = threading.Barrier(contenders)
    results: list[object] = []

    def contend(owner: str) -> None:
        barrier.wait()
        try:
            with db.transaction() as session:
                results.append(leases.acquire(session, pid, owner, TTL, now))
        except Exception as error:  # SQLite may refuse a conflicting writer outright
            results.append(error)

    threads = [
        threading.Thread(target=contend, args=(f"round{round_}-p{i}",)) for i in range(contenders)
    ]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    db.dispose()
    return results


def test_racing_processes_never_both_take_a_lease(database_url: str) -> None:
    with TestClient(create_app(make_settings(database_url))) as client:
        pid = one_participant(client)
    for attempt in range(3):  # the first race is on inserting the row, the next on updating it
        results = race(database_url, pid, NOW + attempt * 2 * TTL, attempt)
        winners = [r for r in results if isinstance(r, int)]
        assert len(winners) == 1, results
        assert winners[0] == attempt + 1
        assert all(isinstance(r, Exception) for r in results if r not in winners)


LEASE_TTL_S = 2.0
"""Long enough that a process holding a connected session renews its lease (every third of
it) through any stall of a loaded machine, short enough that a lapse takes seconds."""


def test_a_second_process_refuses_a_live_session_then_takes_it_over(sqlite_url: str) -> None:
    settings = {"lease_ttl_s": LEASE_TTL_S, "step_ms": 20}
    first = TestClient(create_app(make_settings(sqlite_url, **settings)))
    second = TestClient(create_app(make_settings(sqlite_url, **settings)))
    with first, second:
        create_short_experiment(first, max_steps=400)
        token = enter(first, "short", PROLIFIC_PID="moving")
        to_control(first, token)
        with first.websocket_connect(f"/ws/{token}") as ws:
            trainer = Trainer(ws)
            trainer.through_practice()
            trainer.train(max_steps=5)
            # the first process drives the session: the second refuses it, and says so
            with second.websocket_connect(f"/ws/{token}") as refused:
                error = refused.receive_json()
                assert error["type"] == "error" and error["code"] == "elsewhere"
                with pytest.raises(WebSocketDisconnect) as closed:
                    refused.receive_json()
                assert closed.value.code == CloseCode.ELSEWHERE
            trainer.settle()
        # the socket is gone: the first process stops renewing, and the lease lapses; the
        # second's socket stays open from here on, so that the second keeps renewing it
        with taken_over(second, token) as taken:
            assert taken["phase"] == "training"
            # counted only now: a step the first process took as the socket closed may be
            # stored after the socket is gone; the second resumes at the last step stored
            with services(second).db.session() as session:
                pid = participant(session, token).id
                steps_stored = len(session.scalars(select(Step.id)).all())
                assert taken["last_step"]["step"] == steps_stored - 1 - 19 * 2 - 4  # training
                lease = session.get(SessionLease, pid)
                assert lease is not None and lease.owner == services(second).sessions.owner
                assert lease.epoch == 2
            # and the first process, reached again, now refuses its stale copy
            with first.websocket_connect(f"/ws/{token}") as stale:
                assert stale.receive_json()["code"] == "elsewhere"
            assert pid not in services(first).sessions.sessions


@contextmanager
def taken_over(client: TestClient, token: str) -> Iterator[dict[str, Any]]:
    """The participant's session, once ``client``'s process could take its lease: the
    hello, with the socket open (and the lease renewed) until the block ends."""
    for _ in range(100):
        with client.websocket_connect(f"/ws/{token}") as ws:
            hello: dict[str, Any] = ws.receive_json()
            if hello["type"] == "hello":
                yield hello
                return
        threading.Event().wait(0.1)
    raise AssertionError("the lease never lapsed")


def test_a_restarted_process_takes_over_its_seats_leases_at_once(client: TestClient) -> None:
    db = services(client).db
    create_short_experiment(client)
    ids = []
    for name in ("s1", "s2", "s3"):
        token = enter(client, "short", PROLIFIC_PID=name)
        with db.session() as session:
            ids.append(participant(session, token).id)
    seat, other_seat = "host_a:8001", "host_a:8002"
    dead = leases.new_owner_id(seat)
    elsewhere = leases.new_owner_id(other_seat)
    lookalike = "host_aX8001/1:abcd"  # '_' and ':' taken literally, not as patterns
    with db.transaction() as session:
        assert leases.acquire(session, ids[0], dead, TTL, NOW) == 1
        assert leases.acquire(session, ids[1], elsewhere, TTL, NOW) == 1
        assert leases.acquire(session, ids[2], lookalike, TTL, NOW) == 1
    successor = leases.new_owner_id(seat)
    assert successor.startswith(f"{seat}/") and successor != dead
    with db.transaction() as session:
        assert leases.take_over_seat(session, successor, seat) == 1
    with db.transaction() as session:
        assert leases.acquire(session, ids[0], successor, TTL, NOW + 1) == 2  # at once
        for held in ids[1:]:  # other seats' leases still hold
            assert isinstance(leases.acquire(session, held, successor, TTL, NOW + 1), Exception)


def test_processes_on_one_port_of_two_addresses_have_seats_of_their_own() -> None:
    # hosts that share a machine's name (network namespaces, containers) differ in address
    assert leases.seat_of("10.0.0.11", 8000) != leases.seat_of("10.0.0.12", 8000)
    assert leases.seat_of("10.0.0.11", 8000) != leases.seat_of("10.0.0.11", 8001)
    longest = leases.new_owner_id(leases.seat_of("f" * 39 + ":ffff", 65535))
    assert len(longest) <= SessionLease.__table__.c.owner.type.length  # type: ignore[attr-defined]
