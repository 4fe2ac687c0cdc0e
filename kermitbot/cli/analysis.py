"""The analysis command: a study's data analysed (report), compared with another study's
(compare) or exported (export)."""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

from analysis.analyze import analyze
from analysis.data import Tables, load_from_db, load_from_export, write_export
from analysis.report import write_report
from kermitbot.cli.common import CommandError, run
from kermitbot.cli.progress import progress_bar


def load(args: argparse.Namespace) -> Tables:
    if args.export:
        return load_from_export(Path(args.export))
    if not args.experiment:
        raise CommandError("--experiment is required with --db")
    return load_from_db(args.db, args.experiment, for_analysis=True)


def report(args: argparse.Namespace) -> int:
    tables = load(args)
    bar = progress_bar(args.quiet, "agent")
    analysis = analyze(tables, args.include_simulated, bar, heat_maps=not args.no_heat_maps)
    written = write_report(analysis, Path(args.out))
    for path in written.values():
        print(path)
    return 0


def export(args: argparse.Namespace) -> int:
    tables = load_from_db(args.db, args.experiment)
    if args.format == "minari":
        from analysis.minari_export import write_minari

        written = write_minari(
            tables,
            Path(args.out),
            args.phase,
            args.include_simulated,
            args.author,
            args.author_email,
        )
        if not written:
            raise CommandError(f"no {args.phase} runs to export in {args.experiment!r}")
    elif args.format == "parquet":
        from analysis.tidy import write_parquet

        written = write_parquet(tables, Path(args.out))
    else:
        written = write_export(tables, Path(args.out))
    for path in written:
        print(path)
    return 0


def compare(args: argparse.Namespace) -> int:
    """000's tests between conditions of two experiments (e.g. continuing-task's γ = 0.99
    against local-bias's VI-cont)."""
    import json

    from analysis.compare import compare as compare_experiments
    from analysis.compare import markdown
    from analysis.tidy import write_tests_csv

    if args.export:
        first, second = (load_from_export(Path(folder)) for folder in args.export)
    elif not args.experiments:
        raise CommandError("--experiments SLUG SLUG is required with --db")
    else:
        first, second = (
            load_from_db(args.db, slug, for_analysis=True) for slug in args.experiments
        )
    comparisons = compare_experiments(first, second, args.include_simulated)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    slugs = (first.experiment["slug"], second.experiment["slug"])
    text = markdown(comparisons, slugs)
    (out / "compare.md").write_text(text, encoding="utf-8")
    (out / "compare.json").write_text(
        json.dumps([c.to_dict() for c in comparisons], indent=2, default=str), encoding="utf-8"
    )
    write_tests_csv([c.result for c in comparisons], out / "tests.csv")
    print(text)
    for name in ("compare.md", "compare.json", "tests.csv"):
        print(out / name)
    return 0


def add_source(p: argparse.ArgumentParser, export_help: str, nargs: int | None = None) -> None:
    source = p.add_mutually_exclusive_group(required=True)
    source.add_argument("--db", help="SQLAlchemy URL of the study's database")
    if nargs:
        source.add_argument("--export", nargs=nargs, metavar=("FOLDER",) * nargs, help=export_help)
    else:
        source.add_argument("--export", help=export_help)


def register(commands: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = commands.add_parser(
        "report", help="the papers' analysis: report.html/.md, results.json, figures"
    )
    add_source(p, "a folder written by `analysis export`")
    p.add_argument("--experiment", help="experiment slug (with --db)")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument(
        "--include-simulated", action="store_true", help="analyse simulated participants too"
    )
    p.add_argument("--no-heat-maps", action="store_true", help="skip the Figure 11 replays")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(run=report)
    p = commands.add_parser(
        "export", help="the experiment's raw tables (CSV or Parquet), or Minari datasets"
    )
    p.add_argument("--db", required=True, help="SQLAlchemy URL of the study's database")
    p.add_argument("--experiment", required=True)
    p.add_argument("--out", required=True)
    p.add_argument(
        "--format",
        choices=("csv", "parquet", "minari"),
        default="csv",
        help="minari: one Minari dataset per condition (docs/export.md)",
    )
    p.add_argument(
        "--phase", choices=("training", "practice"), default="training", help="with minari"
    )
    p.add_argument(
        "--include-simulated", action="store_true", help="with minari: simulated runs too"
    )
    p.add_argument("--author", help="with minari: who publishes the datasets")
    p.add_argument("--author-email", help="with minari: how to reach them")
    p.set_defaults(run=export)
    p = commands.add_parser("compare", help=compare.__doc__)
    add_source(p, "two exports", nargs=2)
    p.add_argument("--experiments", nargs=2, metavar=("SLUG", "SLUG"), help="with --db")
    p.add_argument("--out", default="compare", help="output folder (default ./compare)")
    p.add_argument(
        "--include-simulated", action="store_true", help="analyse simulated participants too"
    )
    p.set_defaults(run=compare)


def main(argv: Sequence[str] | None = None) -> int:
    return run("analysis", __doc__ or "", (register,), argv)
