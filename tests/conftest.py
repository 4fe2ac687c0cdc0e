"""Databases for the tests: a fresh SQLite file, or a fresh PostgreSQL database."""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING

import pytest

from kermitbot.harness import databases

if TYPE_CHECKING:
    from fastapi.testclient import TestClient

    from app.settings import Settings


def pytest_runtest_setup(item: pytest.Item) -> None:
    if item.get_closest_marker("hosts") and os.geteuid() != 0:
        pytest.fail(
            "this test makes hosts of its own (network namespaces, a mount, a PostgreSQL "
            "cluster): run it as root, or leave it out with -m 'not hosts'"
        )


def fresh_postgres_url() -> Iterator[str]:
    try:
        yield from databases.fresh_postgres_url()
    except databases.PostgresUnavailableError as error:
        pytest.fail(f"{error} (for the postgres tests)")


@pytest.fixture(params=["sqlite", pytest.param("postgres", marks=pytest.mark.postgres)])
def database_url(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[str]:
    """Each data-layer test runs on SQLite and on the real PostgreSQL server."""
    if request.param == "sqlite":
        yield f"sqlite:///{tmp_path / 'kermitbot.db'}"
    else:
        yield from fresh_postgres_url()


@pytest.fixture
def sqlite_url(tmp_path: Path) -> str:
    return f"sqlite:///{tmp_path / 'kermitbot.db'}"


@pytest.fixture
def postgres_url() -> Iterator[str]:
    """A fresh database on the real PostgreSQL server (for tests that need it alone)."""
    yield from fresh_postgres_url()


@pytest.fixture(
    scope="module", params=["sqlite", pytest.param("postgres", marks=pytest.mark.postgres)]
)
def module_database_url(
    request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory
) -> Iterator[str]:
    """As ``database_url``, shared by a whole module (for fixtures that are costly to set up)."""
    if request.param == "sqlite":
        yield f"sqlite:///{tmp_path_factory.mktemp('module') / 'kermitbot.db'}"
    else:
        yield from fresh_postgres_url()


@pytest.fixture
def settings(database_url: str) -> Settings:
    """The app tests' settings (``tests/app/settings_for_tests.py``) on each database."""
    from tests.app.settings_for_tests import make_settings

    return make_settings(database_url)


@pytest.fixture
def client(settings: Settings) -> Iterator[TestClient]:
    """The app in-process, started and stopped with the test."""
    from fastapi.testclient import TestClient

    from app.main import create_app

    with TestClient(create_app(settings)) as test_client:
        yield test_client
