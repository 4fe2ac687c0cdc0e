"""The migrations build exactly the schema the models declare, on SQLite and PostgreSQL (a
column added to a model without its revision, or the other way round, fails here)."""

from __future__ import annotations

from alembic.autogenerate import compare_metadata
from alembic.migration import MigrationContext
from sqlalchemy import create_engine, inspect

from kermitbot.study.database import upgrade_schema
from kermitbot.study.models import Base


def test_the_upgraded_schema_is_the_models_schema(database_url: str) -> None:
    upgrade_schema(database_url)
    engine = create_engine(database_url)
    try:
        with engine.connect() as connection:
            context = MigrationContext.configure(connection, opts={"compare_type": True})
            differences = compare_metadata(context, Base.metadata)
            assert inspect(connection).has_table("presses")
    finally:
        engine.dispose()
    assert differences == []
