"""Setting a study up from the command line: ``kermitbot experiment``, ``map`` and ``admin``."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from agent.behaviours import TargetBehaviour
from agent.presets import PRESETS
from kermitbot.cli.common import CommandError, add_db, database_url, open_database

if TYPE_CHECKING:
    from app.maps import CheckedMap


def read_map(path: str, name: str | None = None) -> CheckedMap:
    """A map file, checked; its name is the file's unless given."""
    from app.maps import check_map

    file = Path(path)
    return check_map(name or file.stem.lower(), file.read_text(encoding="utf-8"))


def read_behaviour(args: argparse.Namespace, chosen: CheckedMap | None) -> TargetBehaviour | None:
    """The target behaviour of ``--behaviour FILE --teach SENTENCE``, on the chosen map."""
    from app.maps import check_behaviour

    if not args.behaviour:
        return None
    file = Path(args.behaviour)
    grid = chosen.grid if chosen else None
    return check_behaviour(file.read_text(encoding="utf-8"), args.teach or "", grid, file.stem)


def map_and_behaviour(
    args: argparse.Namespace,
) -> tuple[tuple[str, str] | None, TargetBehaviour | None]:
    """``--map`` and ``--behaviour``, checked: the map's (name, text) and the behaviour."""
    from app.maps import MapRefusedError

    try:
        checked = read_map(args.map) if args.map else None
    except MapRefusedError as error:
        raise CommandError(f"the map is not usable: {error}") from error
    return (checked.named_text if checked else None), read_behaviour(args, checked)


def experiment(args: argparse.Namespace) -> int:
    """Create an experiment from a preset, on its map or on a map file of your own."""
    from kermitbot.study.experiments import create_from_preset

    chosen, behaviour = map_and_behaviour(args)
    with open_database(database_url(args)) as db, db.transaction() as session:
        created = create_from_preset(
            session,
            args.preset,
            args.slug,
            map_text=chosen,
            behaviour=behaviour,
            name=args.name or PRESETS[args.preset].title,
            target_per_condition=args.target,
        )
        on = f" on the map {chosen[0]!r}" if chosen else ""
        print(f"experiment {created.slug!r}: the {len(created.conditions)} conditions "
              f"of {args.preset}{on}")  # fmt: skip
    return 0


def map_check(args: argparse.Namespace) -> int:
    """Check a map file as the admin's map editor does: every problem and where it is, or
    what task it makes."""
    from app.maps import MapRefusedError

    try:
        checked = read_map(args.file, args.name)
    except MapRefusedError as error:
        print(f"{args.file}: not a usable map")
        for problem in error.problems:
            print(f"  {problem}")
        return 1
    for line in checked.describe():
        print(line)
    return 0


def read_new_password(from_stdin: bool) -> str:
    """From standard input (one line, for scripts) or typed twice without echo; never an
    argument, which other users of the machine could read in the process list."""
    import getpass
    import sys

    if from_stdin:
        return sys.stdin.readline().rstrip("\r\n")
    password = getpass.getpass("New password: ")
    if getpass.getpass("Again: ") != password:
        raise CommandError("the two passwords differ")
    return password


def admin(args: argparse.Namespace) -> int:
    """Admin accounts: create one, or set the password of one (a lost password)."""
    from app.admin.accounts import create_user, set_password

    password = read_new_password(args.password_stdin)
    with open_database(database_url(args)) as db, db.transaction() as session:
        if args.action == "create-user":
            create_user(session, args.username, password)
            print(f"admin {args.username!r} created")
        else:
            ended = set_password(session, args.username, password)
            print(f"password of {args.username!r} set; {ended} open session(s) ended")
    return 0


def backup(args: argparse.Namespace) -> int:
    """Copy the study's database while the server runs (SQLite; PostgreSQL: says how)."""
    from kermitbot.study.backup import backup as back_up

    print(back_up(database_url(args), Path(args.out)))
    return 0


def add_map_and_behaviour(p: argparse.ArgumentParser) -> None:
    p.add_argument("--map", help="a map file of your own (default: the preset's map)")
    p.add_argument("--behaviour", help="a target behaviour file (agent/behaviours.py's format)")
    p.add_argument("--teach", help="with --behaviour: what participants teach, in a sentence")


def register(commands: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = commands.add_parser("experiment", help=experiment.__doc__)
    p.add_argument("action", choices=("create",))
    p.add_argument("slug", help="the experiment's slug (its link is /study/SLUG)")
    p.add_argument("--preset", required=True, choices=sorted(PRESETS))
    p.add_argument("--name", help="the experiment's name (default: the preset's title)")
    p.add_argument("--target", type=int, default=25, help="participants per condition")
    add_map_and_behaviour(p)
    add_db(p)
    p.set_defaults(run=experiment)
    p = commands.add_parser("map", help=map_check.__doc__)
    p.add_argument("action", choices=("check",))
    p.add_argument("file", help="a map in the text format of agent/maps/")
    p.add_argument("--name", help="the map's name (default: the file's)")
    p.set_defaults(run=map_check)
    p = commands.add_parser("admin", help=admin.__doc__)
    p.add_argument("action", choices=("create-user", "set-password"))
    p.add_argument("username")
    p.add_argument(
        "--password-stdin", action="store_true", help="read the password from standard input"
    )
    add_db(p)
    p.set_defaults(run=admin)
    p = commands.add_parser("backup", help=backup.__doc__)
    p.add_argument("out", help="the new file to write (never overwritten)")
    add_db(p)
    p.set_defaults(run=backup)
