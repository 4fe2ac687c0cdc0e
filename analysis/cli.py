"""The ``analysis`` command: ``report`` and ``export``."""

from __future__ import annotations

import argparse
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import TypeVar

from analysis.analyze import analyze
from analysis.data import DataError, Tables, load_from_db, load_from_export, write_export
from analysis.report import write_report

T = TypeVar("T")


def load(args: argparse.Namespace) -> Tables:
    if args.export:
        return load_from_export(Path(args.export))
    if not args.experiment:
        raise DataError("--experiment is required with --db")
    return load_from_db(args.db, args.experiment)


def progress_bar(quiet: bool):  # type: ignore[no-untyped-def]
    def wrap(items: Iterable[T], label: str) -> Iterable[T]:
        if quiet:
            return items
        from tqdm import tqdm

        bar: Iterable[T] = tqdm(list(items), desc=label, unit="agent")
        return bar

    return wrap


def report(args: argparse.Namespace) -> int:
    tables = load(args)
    analysis = analyze(
        tables, args.include_simulated, progress_bar(args.quiet), heat_maps=not args.no_heat_maps
    )
    written = write_report(analysis, Path(args.out))
    for path in written.values():
        print(path)
    return 0


def export(args: argparse.Namespace) -> int:
    tables = load_from_db(args.db, args.experiment)
    for path in write_export(tables, Path(args.out)):
        print(path)
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="analysis", description="Analyse a Kermitbot experiment.")
    commands = parser.add_subparsers(dest="command", required=True)
    p = commands.add_parser(
        "report", help="the papers' analysis: report.html/.md, results.json, figures"
    )
    source = p.add_mutually_exclusive_group(required=True)
    source.add_argument("--db", help="SQLAlchemy database URL")
    source.add_argument("--export", help="a folder written by `analysis export`")
    p.add_argument("--experiment", help="experiment slug (with --db)")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument(
        "--include-simulated", action="store_true", help="analyse simulated participants too"
    )
    p.add_argument("--no-heat-maps", action="store_true", help="skip the Figure 11 replays")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(run=report)
    p = commands.add_parser("export", help="the experiment's raw tables as documented CSV")
    p.add_argument("--db", required=True)
    p.add_argument("--experiment", required=True)
    p.add_argument("--out", required=True)
    p.set_defaults(run=export)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        result: int = args.run(args)
    except DataError as error:
        print(f"analysis: {error}")
        return 2
    return result
