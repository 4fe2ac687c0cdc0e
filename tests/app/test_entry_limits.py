"""Who may resume a participant's session, how many newcomers an address may start, and the
bounds on what anyone may send or have stored."""

from __future__ import annotations

from collections.abc import Iterator

from fastapi.testclient import TestClient
from sqlalchemy import func, select

from app.main import create_app
from kermitbot.study.models import AuditEntry, Participant, Refusal
from tests.app.settings_for_tests import make_settings

from .factories import create_short_experiment, enter, participant, services, to_control

FIRST = {"PROLIFIC_PID": "pid-7", "STUDY_ID": "st", "SESSION_ID": "session-first"}


def refusals(client: TestClient) -> list[str]:
    with services(client).db.session() as db:
        return list(db.scalars(select(Refusal.reason).order_by(Refusal.id)))


def test_a_worker_id_alone_does_not_open_someone_elses_session(client: TestClient) -> None:
    create_short_experiment(client)
    token = enter(client, "short", **FIRST)
    to_control(client, token)
    client.cookies.clear()  # another browser: no cookie from the first visit
    forged = {**FIRST, "SESSION_ID": "session-guessed"}
    response = client.get("/study/short", params=forged, follow_redirects=False)
    assert response.status_code == 200 and token not in response.text
    assert "continue it there" in response.text
    assert refusals(client) == ["identity-unconfirmed"]
    with services(client).db.session() as db:
        refusal = db.scalar(select(Refusal))
        assert refusal is not None and refusal.participant_id == participant(db, token).id
        assert db.scalar(select(func.count()).select_from(Participant)) == 1


def test_the_first_visits_cookie_or_session_id_resumes(client: TestClient) -> None:
    create_short_experiment(client)
    token = enter(client, "short", **FIRST)
    # the same browser (its cookie), with a new Prolific session id
    assert enter(client, "short", **{**FIRST, "SESSION_ID": "another"}) == token
    client.cookies.clear()
    assert enter(client, "short", **FIRST) == token  # Prolific's id of the same session
    assert refusals(client) == []


def test_mturk_resumes_by_its_assignment(client: TestClient) -> None:
    create_short_experiment(client)
    mturk = {"workerId": "W5", "assignmentId": "A5", "hitId": "H5"}
    token = enter(client, "short", **mturk)
    client.cookies.clear()
    assert enter(client, "short", **mturk) == token
    client.cookies.clear()
    other = client.get("/study/short", params={**mturk, "assignmentId": "A6"})
    assert "continue it there" in other.text
    assert refusals(client) == ["identity-unconfirmed"]


def test_an_address_may_start_only_so_many_newcomers(sqlite_url: str) -> None:
    settings = make_settings(sqlite_url, newcomers_per_address=3)
    with TestClient(create_app(settings)) as client:
        create_short_experiment(client)
        create_short_experiment(client, "other")
        tokens = [
            enter(client, "short", PROLIFIC_PID=f"n{i}", SESSION_ID=f"s{i}") for i in range(3)
        ]
        client.cookies.clear()
        fourth = client.get("/study/short", params={"PROLIFIC_PID": "n3"}, follow_redirects=False)
        assert fourth.status_code == 200 and "try again in a while" in fourth.text
        # those already in carry on, and another experiment counts its own newcomers
        assert enter(client, "short", PROLIFIC_PID="n0", SESSION_ID="s0") == tokens[0]
        enter(client, "other", PROLIFIC_PID="n9")
        assert refusals(client) == ["rate-limited"]


def test_the_newcomer_limit_is_counted_in_the_database(client: TestClient) -> None:
    """Counted in the database, so every server process on it counts together (here: two
    apps on one database, as two processes would be)."""
    from app.attempt_limits import allow, throttle_key

    key = throttle_key("enter", "1", "203.0.113.9")
    with services(client).db.transaction() as db:
        assert [allow(db, key, 2, 60.0, 1000.0) for _ in range(3)] == [True, True, False]
    with services(client).db.transaction() as db:
        assert not allow(db, key, 2, 60.0, 1010.0)  # the same window
        assert allow(db, key, 2, 60.0, 1081.0)  # a new one
    assert "203.0.113.9" not in key


def test_large_bodies_are_refused_before_they_are_read(client: TestClient) -> None:
    create_short_experiment(client)
    token = enter(client, "short", PROLIFIC_PID="big")
    huge = {"agree": "yes", "filler": "x" * 300_000}
    assert client.post(f"/p/{token}/consent", data=huge).status_code == 413

    def chunks() -> Iterator[bytes]:
        for _ in range(40):
            yield b"x" * 10_000

    chunked = client.post(
        f"/p/{token}/consent",
        content=chunks(),
        headers={"content-type": "application/x-www-form-urlencoded"},
    )
    assert chunked.status_code == 413
    with services(client).db.session() as db:
        assert participant(db, token).stage == "consent"
    assert client.post(f"/p/{token}/consent", data={"agree": "yes"}).status_code == 200


def test_no_stored_string_is_longer_than_its_column(client: TestClient) -> None:
    create_short_experiment(client)
    response = client.get(
        "/study/short",
        params={"PROLIFIC_PID": "ua", **{f"extra{i}": "v" for i in range(100)}},
        headers={"user-agent": "U" * 100_000},
        follow_redirects=False,
    )
    token = response.headers["location"].rsplit("/", 1)[-1]
    client.post("/admin/login", data={"username": "n" * 100_000, "password": "x"})
    with services(client).db.session() as db:
        who = participant(db, token)
        assert who.user_agent == "U" * 4000
        assert len(who.url_params) == 32
        failed = db.scalar(select(AuditEntry).where(AuditEntry.action == "login-failed"))
        assert failed is not None and failed.detail["username"] == "n" * 64
