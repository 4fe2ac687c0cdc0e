"""Backups of a study's database while the server runs.

SQLite: SQLite's online backup API copies one consistent snapshot of the database (the pages
as of the moment the copy starts, whatever the server commits meanwhile) into a new file,
which is written beside the destination and renamed into place only when complete. To
restore, stop the server and put the file where ``KERMITBOT_DATABASE_URL`` points.

PostgreSQL: ``pg_dump`` does the same (a consistent snapshot, without stopping the server);
``pg_dump_command`` says how.
"""

from __future__ import annotations

import os
import sqlite3
from pathlib import Path

from sqlalchemy.engine import URL, make_url


class BackupError(ValueError):
    """The backup cannot be made as asked (the message says why and what to do)."""


def pg_dump_command(url: str, out: Path) -> str:
    """The ``pg_dump`` call that backs up the PostgreSQL database at ``url`` into ``out``
    (without the password, which ``pg_dump`` reads from ``PGPASSWORD`` or ``~/.pgpass``)."""
    given = make_url(url)
    plain = URL.create("postgresql", given.username, None, given.host, given.port, given.database)
    return f"pg_dump --format=custom --file {out} '{plain.render_as_string()}'"


def backup(url: str, out: Path) -> Path:
    """A consistent copy of the database at ``url`` in the new file ``out``."""
    parsed = make_url(url)
    if parsed.get_backend_name() == "postgresql":
        raise BackupError(
            f"a PostgreSQL database is backed up with pg_dump: {pg_dump_command(url, out)}"
        )
    if (
        parsed.get_backend_name() != "sqlite"
        or not parsed.database
        or parsed.database == ":memory:"
    ):
        shown = parsed.render_as_string()  # its password, if any, hidden
        raise BackupError(f"only a SQLite file or PostgreSQL can be backed up, not {shown}")
    source = Path(parsed.database)
    if not source.is_file():
        raise BackupError(f"no database file at {source}")
    if out.exists():
        raise BackupError(f"{out} exists already: choose a new file (a backup never overwrites)")
    partial = out.with_name(f".{out.name}.partial")
    reader = sqlite3.connect(f"{source.resolve().as_uri()}?mode=ro", uri=True)
    try:
        writer = sqlite3.connect(partial)
        try:
            reader.backup(writer)  # in one step: the whole snapshot of one moment
        finally:
            writer.close()
    finally:
        reader.close()
    os.replace(partial, out)
    return out
