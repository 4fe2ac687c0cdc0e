"""A fresh PostgreSQL database on the machine's server, dropped afterwards: for the tests and
the benchmarks that run on PostgreSQL."""

from __future__ import annotations

import secrets
from collections.abc import Iterator

POSTGRES_ADMIN = "postgresql://postgres@127.0.0.1:5432/test"


class PostgresUnavailableError(RuntimeError):
    """The PostgreSQL server at 127.0.0.1:5432 did not answer."""


def fresh_postgres_url() -> Iterator[str]:
    """Yields the URL of a new, empty database; drops it (and its connections) after."""
    import psycopg

    name = f"kermitbot_test_{secrets.token_hex(4)}"
    try:
        admin = psycopg.connect(POSTGRES_ADMIN, autocommit=True, connect_timeout=5)
    except psycopg.OperationalError as error:
        raise PostgresUnavailableError(
            f"PostgreSQL at 127.0.0.1:5432 is required: {error}"
        ) from error
    with admin:
        admin.execute(f'CREATE DATABASE "{name}"')
    try:
        yield f"postgresql+psycopg://postgres@127.0.0.1:5432/{name}"
    finally:
        with psycopg.connect(POSTGRES_ADMIN, autocommit=True) as admin:
            admin.execute(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')
