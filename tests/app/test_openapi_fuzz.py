"""Every HTTP route, fuzzed with schemathesis from the app's own OpenAPI schema.

Requests are generated for every operation (random path parameters, queries and form
bodies); half of them name a real participant, and they are sent by a logged-in admin, half
of them with the right CSRF token, so that the checks behind the refusals are reached too.
Outcome required: no response is a server error, and the database is intact afterwards.
"""

from __future__ import annotations

import zlib
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import pytest
import schemathesis
from fastapi import FastAPI
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, settings
from sqlalchemy import text

from app.main import create_app
from tests.app.settings_for_tests import make_settings

from .factories import create_short_experiment, enter, log_in, services, to_control


@dataclass
class Api:
    app: FastAPI
    client: TestClient
    token: str
    csrf: str
    calls: int = 0


@pytest.fixture(scope="module")
def api(module_database_url: str) -> Iterator[Api]:
    app = create_app(make_settings(module_database_url))
    with TestClient(app, raise_server_exceptions=False) as client:
        create_short_experiment(client)
        token = enter(client, "short", PROLIFIC_PID="fuzzed")
        to_control(client, token)
        yield Api(app, client, token, log_in(client))


@pytest.fixture(scope="module")
def api_schema(api: Api) -> Any:
    return schemathesis.openapi.from_dict(api.app.openapi())


schema = schemathesis.pytest.from_fixture("api_schema")


def coin(case: Any, salt: str) -> bool:
    """A fair coin decided by the case itself, so that a failing example replays."""
    key = f"{salt}|{case.method}|{case.path_parameters}|{case.query}|{case.body}"
    return zlib.crc32(key.encode()) % 2 == 0


@schema.parametrize()
@settings(
    max_examples=30,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
def test_no_route_gives_a_server_error(case: Any, api: Api) -> None:
    if "token" in (case.path_parameters or {}) and coin(case, "token"):
        case.path_parameters["token"] = api.token
    headers = {"x-csrf-token": api.csrf} if coin(case, "csrf") else {}
    request = case.as_transport_kwargs(base_url="http://testserver", headers=headers)
    request.pop("cookies", None)  # the client's own cookie (the admin's session) is used
    response = api.client.request(**request, follow_redirects=False)
    api.calls += 1
    assert response.status_code < 500, (case.method, case.formatted_path, response.text[:300])
    if case.path == "/admin/logout" and response.status_code < 400:
        api.csrf = log_in(api.client)  # stay logged in for the rest


def test_the_database_is_intact_after_the_fuzzing(api: Api) -> None:
    assert api.calls > 100  # the fuzzing above ran (this test runs after it, in file order)
    db = services(api.client).db
    if db.url.startswith("sqlite"):  # PostgreSQL enforces its constraints at every commit
        with db.session() as session:
            assert session.execute(text("PRAGMA integrity_check")).scalar() == "ok"
            assert session.execute(text("PRAGMA foreign_key_check")).all() == []
    assert api.client.get("/healthz").json() == {"status": "ok"}


HOSTILE = ["\x00", "a\x00b", "x" * 100_000, "é\uffff", "' OR 1=1 --", "<script>1</script>"]


def test_hostile_form_values_never_give_a_server_error(api: Api) -> None:
    """The routes that read their forms themselves (absent from the schema's bodies) get NUL
    bytes, non-characters, huge and injection-shaped values, and bytes that are not UTF-8, in
    every field they read."""
    fields = {
        "/admin/login": ["username", "password"],
        "/admin/experiments": ["preset", "slug", "name", "csrf"],
        "/admin/experiments/custom": ["slug", "name", "conditions", "csrf"],
        "/admin/experiments/short/settings": ["target", "completion_code", "redirect_url"],
        f"/p/{api.token}/consent": ["agree"],
        f"/p/{api.token}/survey": ["strategy", "difficulty", "comments"],
    }
    for path, names in fields.items():
        for value in HOSTILE:
            form = {name: value for name in names}
            response = api.client.post(
                path, data=form, headers={"x-csrf-token": api.csrf}, follow_redirects=False
            )
            assert response.status_code < 500, (path, value[:20], response.text[:300])
        not_utf8 = "&".join(f"{name}=%ff%fe%00" for name in names)
        response = api.client.post(
            path,
            content=not_utf8,
            headers={
                "x-csrf-token": api.csrf,
                "content-type": "application/x-www-form-urlencoded",
            },
            follow_redirects=False,
        )
        assert response.status_code < 500, (path, "not UTF-8", response.text[:300])
    api.csrf = log_in(api.client)
