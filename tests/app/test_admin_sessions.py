"""Admin sessions live in the database: logout and revocation end them for good, they
expire, and login attempts are counted where every process sees them."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import select, update

from app.admin import auth
from app.admin.auth import COOKIE
from app.main import create_app
from app.settings import Settings
from kermitbot.study.models import AdminSession

from .factories import log_in, services

HTML = {"accept": "text/html"}


def logged_in(client: TestClient) -> bool:
    return client.get("/admin", headers=HTML, follow_redirects=False).status_code == 200


def test_a_cookie_is_worthless_after_logout(client: TestClient, settings: Settings) -> None:
    csrf = log_in(client)
    cookie = client.cookies[COOKIE]
    client.post("/admin/logout", data={"csrf": csrf})
    with TestClient(create_app(settings)) as thief:  # the old cookie, kept elsewhere
        thief.cookies.set(COOKIE, cookie)
        assert not logged_in(thief)
        assert thief.get("/admin/api/jobs/x").status_code == 401
    with services(client).db.session() as db:  # the secret itself is never stored
        ids = db.scalars(select(AdminSession.id)).all()
        assert ids and cookie not in ids


def test_sessions_are_listed_and_revocable(client: TestClient, settings: Settings) -> None:
    with TestClient(create_app(settings)) as laptop:
        log_in(laptop)
        csrf = log_in(client)
        page = client.get("/admin/sessions").text
        assert page.count("Revoke") == 2 and "(this browser)" in page
        with services(client).db.session() as db:
            other = db.scalar(
                select(AdminSession.id).where(
                    AdminSession.id != auth.session_id_of(client.cookies[COOKIE])
                )
            )
        assert other is not None
        revoked = client.post(f"/admin/sessions/{other}/revoke", data={"csrf": csrf})
        assert revoked.status_code == 200
        assert not logged_in(laptop) and logged_in(client)
        assert client.get("/admin/sessions").text.count("Revoke") == 1


def test_a_session_expires(client: TestClient) -> None:
    log_in(client)
    assert logged_in(client)
    with services(client).db.transaction() as db:
        db.execute(update(AdminSession).values(expires_at=0.0))
    assert not logged_in(client)


def test_login_attempts_are_counted_for_every_process(settings: Settings) -> None:
    """Two apps on one database, as two server processes: their attempts add up."""
    wrong = {"username": "admin", "password": "wrong"}
    with TestClient(create_app(settings)) as first, TestClient(create_app(settings)) as second:
        for _ in range(3):
            assert first.post("/admin/login", data=wrong).status_code == 401
        codes = [second.post("/admin/login", data=wrong).status_code for _ in range(3)]
        assert codes == [401, 401, 429]


def test_simultaneous_guesses_are_counted_before_they_are_checked(client: TestClient) -> None:
    wrong = {"username": "admin", "password": "wrong"}
    with ThreadPoolExecutor(8) as pool:
        codes = list(
            pool.map(lambda _: client.post("/admin/login", data=wrong).status_code, range(24))
        )
    assert codes.count(401) == 5 and codes.count(429) == 19


def test_an_unknown_name_costs_the_same_verification(
    client: TestClient, monkeypatch: pytest.MonkeyPatch
) -> None:
    checked: list[str] = []
    real = auth.check_password

    def counting(stored: str, password: str) -> bool:
        checked.append(stored)
        return real(stored, password)

    monkeypatch.setattr(auth, "check_password", counting)
    client.post("/admin/login", data={"username": "nobody", "password": "x"})
    client.post("/admin/login", data={"username": "admin", "password": "x"})
    assert len(checked) == 2 and checked[0] == auth.UNKNOWN_USER_HASH
    assert checked[1].startswith("$argon2") and checked[1] != checked[0]
