"""What every command shares: the ``--db`` option and its default, the database a command
works on, and the one place where a user's mistake becomes a message and exit code 2."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from kermitbot.study.database import Database

Register = Callable[["argparse._SubParsersAction[argparse.ArgumentParser]"], None]
"""A command module's ``register``: adds its parsers, each beside its command."""

USAGE_ERROR = 2


class CommandError(Exception):
    """A mistake in what the user asked for, said in one line (exit code 2)."""


USER_ERRORS: tuple[type[Exception], ...] = (CommandError, ValueError, KeyError, FileNotFoundError)
"""What a command raises for bad input: every domain error here is a ``ValueError`` (an
unknown preset or population is a ``KeyError``); anything else is a bug and keeps its
traceback."""


def add_db(parser: argparse.ArgumentParser, what: str = "the study's database") -> None:
    from app.settings import Settings

    default = Settings.model_fields["database_url"].default
    parser.add_argument(
        "--db", help=f"SQLAlchemy URL of {what} (default: $KERMITBOT_DATABASE_URL, else {default})"
    )


def database_url(args: argparse.Namespace) -> str:
    """``--db``, or the server's database (its settings: environment and ``.env``)."""
    if args.db:
        return str(args.db)
    from app.settings import Settings

    return Settings().database_url


@contextmanager
def open_database(url: str) -> Iterator[Database]:
    """The database at ``url``, its schema upgraded, disposed of afterwards."""
    from kermitbot.study.database import Database, upgrade_schema

    upgrade_schema(url)
    db = Database(url)
    try:
        yield db
    finally:
        db.dispose()


def message_of(error: Exception) -> str:
    return str(error.args[0]) if isinstance(error, KeyError) and error.args else str(error)


def run(
    prog: str, description: str, modules: Sequence[Register], argv: Sequence[str] | None
) -> int:
    """Parse ``argv`` against every module's commands and run the chosen one."""
    parser = argparse.ArgumentParser(prog=prog, description=description)
    commands = parser.add_subparsers(dest="command", required=True)
    for register in modules:
        register(commands)
    args = parser.parse_args(argv)
    try:
        result: int = args.run(args)
    except USER_ERRORS as error:
        print(f"{prog} {args.command}: {message_of(error)}", file=sys.stderr)
        return USAGE_ERROR
    return result
