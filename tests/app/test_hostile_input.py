"""Hostile and broken input on the participant socket: floods, fuzzed messages, headers."""

from __future__ import annotations

import json
import time
from collections.abc import Iterator
from typing import Any

import pytest
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from sqlalchemy import func, select

from app.main import create_app
from kermitbot.study.models import Press, Run, SessionEvent, Step
from tests.app.live_helpers import wait_for_event
from tests.app.settings_for_tests import make_settings

from .factories import create_short_experiment, enter, participant, services, to_control
from .ws_driver import Trainer

json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False) | st.text(max_size=30),
    lambda inner: (
        st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4)
    ),
    max_leaves=12,
)
message_like = st.fixed_dictionaries(
    {"type": st.sampled_from(["press", "shown", "move", "ping", "visibility", "ready", "nope"])},
    optional={
        "seq": json_values, "value": json_values, "key": json_values, "t": json_values,
        "step": json_values, "repeat": json_values, "phase": json_values, "action": json_values,
        "id": json_values, "hidden": json_values, "rtt_ms": json_values,
    },
)  # fmt: skip


def in_training(client: TestClient, max_steps: int) -> tuple[str, Any]:
    create_short_experiment(client, max_steps=max_steps)
    token = enter(client, "short", PROLIFIC_PID="hostile")
    to_control(client, token)
    return token, None


def test_security_headers_on_pages(sqlite_url: str) -> None:
    with TestClient(create_app(make_settings(sqlite_url))) as client:
        response = client.get("/study/demo", follow_redirects=True)
        csp = response.headers["content-security-policy"]
        assert "script-src 'self'" in csp and "frame-ancestors 'none'" in csp
        assert "unsafe-inline" not in csp
        assert response.headers["x-content-type-options"] == "nosniff"
        assert response.headers["referrer-policy"] == "no-referrer"
        assert "<script>" not in response.text  # no inline script on any page


def test_a_flood_of_presses_is_throttled_recorded_and_not_credited(sqlite_url: str) -> None:
    rate = 100.0
    app = create_app(make_settings(sqlite_url, max_messages_per_s=rate))
    with TestClient(app) as client:
        token, _ = in_training(client, max_steps=400)
        with client.websocket_connect(f"/ws/{token}") as ws:
            trainer = Trainer(ws)
            trainer.through_practice()
            trainer.until("hello")
            time.sleep(2.0)  # from empty, the bucket refills to its burst (2·rate) in 2 s
            ws.send_json({"type": "ready"})
            step = trainer.until("step")
            for seq in range(1000, 3000):
                press = {"type": "press", "seq": seq, "value": 1, "key": "/", "t": 5.0}
                ws.send_json({**press, "step": step["step"], "phase": "training"})
            assert trainer.until("error")["code"] == "rate-limited"
        with services(client).db.session() as db:
            flood = Press.seq >= 1000
            stored = db.scalar(select(func.count()).select_from(Press).where(flood))
            first, last = db.execute(
                select(func.min(Press.server_time), func.max(Press.server_time)).where(flood)
            ).one()
            # The server reads the flood after the client has sent it, so bound what it let
            # through by its own clock: the burst plus what the bucket refilled meanwhile.
            assert stored is not None and 0 < stored <= 2 * rate + rate * (last - first) + 1
            assert stored < 2000
            errors = db.execute(
                select(SessionEvent.detail, SessionEvent.server_time).where(
                    SessionEvent.kind == "protocol-error"
                )
            ).all()
            assert any(detail["code"] == "rate-limited" for detail, _ in errors)
            times = sorted(t for _, t in errors)
            assert len(errors) <= 1 + (times[-1] - times[0])  # recorded, at most once a second


@pytest.fixture(scope="module")
def fuzz_target(module_database_url: str) -> Iterator[tuple[TestClient, str]]:
    """One participant in a long training run, shared by all fuzzing examples (whose
    thousands of messages in a few seconds would otherwise meet the participant's rate
    limit, which has tests of its own)."""
    settings = make_settings(module_database_url, step_ms=20, max_messages_per_s=100_000)
    with TestClient(create_app(settings)) as client:
        token, _ = in_training(client, max_steps=100_000)
        with client.websocket_connect(f"/ws/{token}") as ws:
            trainer = Trainer(ws)
            trainer.through_practice()
        yield client, token


@settings(
    max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    messages=st.lists(st.tuples(message_like | json_values, st.booleans()), min_size=1, max_size=20)
)
def test_fuzzed_messages_never_break_the_run(
    fuzz_target: tuple[TestClient, str], messages: list[tuple[Any, bool]]
) -> None:
    client, token = fuzz_target
    with client.websocket_connect(f"/ws/{token}") as ws:
        for message, truncate in messages:
            text = json.dumps(message)
            ws.send_text(text[: len(text) // 2] if truncate else text)
        ws.send_json({"type": "ping", "id": 424242, "t": 1.0})
        while True:  # the session still answers, with well-formed replies only
            reply = ws.receive_json()
            assert isinstance(reply, dict) and "type" in reply
            if reply["type"] == "pong" and reply["id"] == 424242:
                break
    with services(client).db.session() as db:
        for run in db.scalars(select(Run)):
            indexes = db.scalars(
                select(Step.index).where(Step.run_id == run.id).order_by(Step.index)
            ).all()
            assert list(indexes) == list(range(len(indexes)))  # no corrupted or missing steps


def test_values_the_database_cannot_store_are_refused_and_the_socket_stays(
    fuzz_target: tuple[TestClient, str],
) -> None:
    client, _ = fuzz_target  # a participant of its own: the fuzzed one may be paused or gone
    token = enter(client, "short", PROLIFIC_PID="nul-key")
    to_control(client, token)
    with client.websocket_connect(f"/ws/{token}") as ws:
        trainer = Trainer(ws)
        trainer.through_practice()
        trainer.until("hello")
        ws.send_json({"type": "ready"})
        step = trainer.until("step")
        press = {"type": "press", "seq": 900_001, "value": 1, "t": 2.0, "step": step["step"]}
        ws.send_json({**press, "key": "\x00"})
        assert trainer.until("error")["code"] == "invalid"
        ws.send_json({**press, "key": "/"})  # the same socket goes on working
        while 900_001 not in trainer.inbox.acked:
            trainer.receive()
    with services(client).db.session() as db:
        mine = select(Run.id).where(Run.participant_id == participant(db, token).id)
        keys = db.scalars(
            select(Press.key).where(Press.seq == 900_001, Press.run_id.in_(mine))
        ).all()
        assert keys == ["/"]


def row_counts(client: TestClient) -> dict[str, int]:
    with services(client).db.session() as db:
        return {
            table.__tablename__: db.scalar(select(func.count()).select_from(table)) or 0
            for table in (Run, Step, Press, SessionEvent)
        }


def feedback_by_participant(client: TestClient) -> dict[int, int]:
    with services(client).db.session() as db:
        rows = db.execute(
            select(Run.participant_id, func.count(Press.id))
            .join(Press, Press.run_id == Run.id)
            .group_by(Run.participant_id)
        ).all()
    return {pid: count for pid, count in rows}


def test_a_participant_reaches_only_their_own_run(sqlite_url: str) -> None:
    with TestClient(create_app(make_settings(sqlite_url, step_ms=20))) as client:
        create_short_experiment(client, max_steps=400)
        mine = enter(client, "short", PROLIFIC_PID="me")
        theirs = enter(client, "short", PROLIFIC_PID="them")
        to_control(client, mine)
        to_control(client, theirs)
        with client.websocket_connect(f"/ws/{theirs}") as ws:
            trainer = Trainer(ws)
            trainer.through_practice()
            trainer.settle()
        wait_for_event(client, "disconnect")  # their socket's last event is in
        with services(client).db.session() as db:
            mine_id, theirs_id = participant(db, mine).id, participant(db, theirs).id
        before = row_counts(client)
        # guessed, truncated or altered tokens reach nothing, on every participant route
        forged = [mine[:-1] + ("A" if mine[-1] != "A" else "B"), mine[:16], "x" * 32]
        for token in forged:
            assert client.get(f"/p/{token}").status_code == 404
            assert client.post(f"/p/{token}/consent", data={"agree": "yes"}).status_code == 404
            assert client.post(f"/p/{token}/instructions").status_code == 404
            assert client.post(f"/p/{token}/survey", data={"strategy": "x"}).status_code == 404
            with client.websocket_connect(f"/ws/{token}") as ws:
                assert ws.receive_json()["code"] == "unknown-participant"
        assert row_counts(client) == before
        theirs_before = feedback_by_participant(client)[theirs_id]
        # my socket's presses land in my runs only, whatever steps they name
        with client.websocket_connect(f"/ws/{mine}") as ws:
            trainer = Trainer(ws)
            trainer.through_practice()
            trainer.settle()
        after = feedback_by_participant(client)
        assert after[mine_id] > 0 and after[theirs_id] == theirs_before


def test_reconnecting_gives_no_fresh_burst(sqlite_url: str) -> None:
    """The budget is the participant's: a flood split over many connections is throttled
    as one (a new connection used to start with a full burst of its own)."""
    rate = 20.0
    app = create_app(make_settings(sqlite_url, max_messages_per_s=rate))
    with TestClient(app) as client:
        token, _ = in_training(client, max_steps=400)
        refused_on = None
        for connection in range(4):
            with client.websocket_connect(f"/ws/{token}") as ws:
                trainer = Trainer(ws)
                trainer.until("hello")
                for n in range(int(rate)):  # half a burst on each connection
                    ws.send_json({"type": "ping", "id": n, "t": 1.0})
                ws.send_json({"type": "ping", "id": 999, "t": 1.0})
                while (message := trainer.receive())["type"] != "pong" or message["id"] != 999:
                    if message["type"] == "error" and message["code"] == "rate-limited":
                        refused_on = connection
                        break
            if refused_on is not None:
                break
        # 21 messages a connection: each within a burst of 40, 84 in all far beyond it
        assert refused_on is not None and refused_on >= 1
