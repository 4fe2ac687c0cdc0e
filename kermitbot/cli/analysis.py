"""The ``analysis`` command: ``report`` and ``export``."""

from __future__ import annotations

import argparse
from collections.abc import Iterable, Sequence, Sized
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
    return load_from_db(args.db, args.experiment, for_analysis=True)


def progress_bar(quiet: bool):  # type: ignore[no-untyped-def]
    def wrap(items: Iterable[T], label: str) -> Iterable[T]:
        if quiet:
            return items
        from tqdm import tqdm

        total = len(items) if isinstance(items, Sized) else None
        bar: Iterable[T] = tqdm(items, desc=label, unit="agent", total=total)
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
    if args.format == "parquet":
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
        raise DataError("--experiments SLUG SLUG is required with --db")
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


def power(args: argparse.Namespace) -> int:
    """Participants per condition for a named test to reach a power, by simulation."""
    import json

    from analysis.populations import population_named
    from analysis.power import (
        POWER_TESTS,
        power_curve,
        power_figure,
        power_markdown,
        simulated_pools,
    )

    if args.test not in POWER_TESTS:
        raise DataError(f"unknown test {args.test!r}; tests: {', '.join(POWER_TESTS)}")
    try:
        population = population_named(args.population, args.db)
        pools = simulated_pools(
            args.preset, population, tuple(args.pair), args.pool, args.seed, args.workers,
            not args.quiet,
        )  # fmt: skip
        ns = list(range(args.n_min, args.n_max + 1, args.n_step))
        bar = progress_bar(args.quiet)
        curve = power_curve(
            args.test, (args.pair[0], args.pair[1]), pools, ns, args.studies, args.alpha,
            args.power, args.seed, progress=lambda items: bar(items, "power by N"),
        )  # fmt: skip
    except (KeyError, ValueError) as error:
        raise DataError(str(error)) from error
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    text = power_markdown(curve, args.preset, population.name, population.description)
    (out / "power.md").write_text(text)
    (out / "power.json").write_text(json.dumps(curve.to_dict(), indent=2))
    power_figure(curve, out / "power.png")
    print(text)
    for name in ("power.md", "power.json", "power.png"):
        print(out / name)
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
    p = commands.add_parser(
        "export", help="the experiment's raw tables, as documented CSV or as Parquet"
    )
    p.add_argument("--db", required=True)
    p.add_argument("--experiment", required=True)
    p.add_argument("--out", required=True)
    p.add_argument("--format", choices=("csv", "parquet"), default="csv")
    p.set_defaults(run=export)
    p = commands.add_parser("compare", help=compare.__doc__)
    source = p.add_mutually_exclusive_group(required=True)
    source.add_argument("--db", help="SQLAlchemy database URL holding both experiments")
    source.add_argument("--export", nargs=2, metavar=("FOLDER", "FOLDER"), help="two exports")
    p.add_argument("--experiments", nargs=2, metavar=("SLUG", "SLUG"), help="with --db")
    p.add_argument("--out", default="compare", help="output folder (default ./compare)")
    p.add_argument(
        "--include-simulated", action="store_true", help="analyse simulated participants too"
    )
    p.set_defaults(run=compare)
    p = commands.add_parser("power", help=power.__doc__)
    p.add_argument("--preset", required=True)
    p.add_argument("--population", default="crowd", help="built-in, or fitted:SLUG (with --db)")
    p.add_argument("--pair", nargs=2, required=True, metavar=("A", "B"), help="two conditions")
    p.add_argument(
        "--test",
        default="fisher-success",
        help="fisher-success, mwu-episodes-finished or mwu-time-to-goal",
    )
    p.add_argument("--alpha", type=float, default=0.05)
    p.add_argument("--power", type=float, default=0.8, help="the power to reach")
    p.add_argument("--n-min", type=int, default=5)
    p.add_argument("--n-max", type=int, default=60)
    p.add_argument("--n-step", type=int, default=5)
    p.add_argument("--studies", type=int, default=200, help="simulated studies per N")
    p.add_argument("--pool", type=int, default=300, help="simulated trainers per condition")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, help="processes (default: every core)")
    p.add_argument("--db", help="database of a fitted population")
    p.add_argument("--out", default="power", help="output folder (default ./power)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(run=power)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        result: int = args.run(args)
    except DataError as error:
        print(f"analysis: {error}")
        return 2
    return result
