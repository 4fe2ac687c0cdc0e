"""The experimenter's account and links: `kermitbot admin set-password` and `create-user` (a
lost password recovered from the command line, the old one and its sessions no longer
valid), and the warning while recruitment links name this machine only."""

from __future__ import annotations

import io

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import select

from app.settings import Settings
from kermitbot.cli.main import main as kermitbot
from kermitbot.study.models import AuditEntry
from tests.app.factories import ADMIN_PASSWORD, log_in, services

NEW_PASSWORD = "a new long password"


def run(monkeypatch: pytest.MonkeyPatch, settings: Settings, password: str, *args: str) -> int:
    monkeypatch.setattr("sys.stdin", io.StringIO(password + "\n"))
    return kermitbot(["admin", *args, "--db", settings.database_url, "--password-stdin"])


def status_of_admin_page(client: TestClient) -> int:
    return client.get("/admin", headers={"accept": "text/html"}, follow_redirects=False).status_code


def test_set_password_replaces_the_old_one_and_ends_its_sessions(
    client: TestClient, settings: Settings, monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:  # fmt: skip
    log_in(client)
    assert status_of_admin_page(client) == 200
    assert run(monkeypatch, settings, NEW_PASSWORD, "set-password", "admin") == 0
    assert "1 open session(s) ended" in capsys.readouterr().out
    assert status_of_admin_page(client) == 303  # logged out: the session ended
    refused = client.post("/admin/login", data={"username": "admin", "password": ADMIN_PASSWORD})
    assert refused.status_code == 401
    log_in(client, NEW_PASSWORD)
    assert status_of_admin_page(client) == 200
    with services(client).db.session() as db:
        actions = db.scalars(select(AuditEntry.action)).all()
    assert "admin-password-set" in actions


def test_create_user_and_the_errors_that_change_nothing(
    client: TestClient, settings: Settings, monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:  # fmt: skip
    assert run(monkeypatch, settings, NEW_PASSWORD, "set-password", "nobody") == 2
    assert "no admin 'nobody'; admins: admin" in capsys.readouterr().err
    assert run(monkeypatch, settings, "short", "set-password", "admin") == 2
    assert "at least 10 characters" in capsys.readouterr().err
    log_in(client)  # the failed attempts left the password as it was
    assert run(monkeypatch, settings, NEW_PASSWORD, "create-user", "admin") == 2
    assert "exists" in capsys.readouterr().err
    assert run(monkeypatch, settings, NEW_PASSWORD, "create-user", "second") == 0
    client.cookies.clear()
    response = client.post("/admin/login", data={"username": "second", "password": NEW_PASSWORD})
    assert response.status_code == 200


def test_the_admin_page_says_when_recruitment_links_are_local(
    client: TestClient, settings: Settings
) -> None:
    log_in(client)
    page = client.get("/admin/experiments/demo").text
    assert 'id="local-links"' in page and "KERMITBOT_PUBLIC_URL is not set" in page
    assert settings.base_url in page
    public = settings.model_copy(update={"public_url": "https://study.example.org"})
    assert public.local_links_notice is None
    assert f"{public.base_url}/study/demo" == "https://study.example.org/study/demo"
