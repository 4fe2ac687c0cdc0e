"""The ``kermitbot`` command."""

from __future__ import annotations

import argparse
import logging
from collections.abc import Sequence
from typing import TYPE_CHECKING

from agent.behaviours import TargetBehaviour
from agent.config import ALGORITHMS, LearnerConfig
from agent.gridworld import ACTIONS, TaskSpec, make_task, optimal_actions
from agent.learner import Learner
from agent.presets import PRESETS
from agent.timing import seconds_to_next_step
from agent.trainers import POPULATIONS

if TYPE_CHECKING:
    from app.maps import CheckedMap

POPULATION_HELP = (
    f"trainers: {', '.join(sorted(POPULATIONS))}, or fitted:SLUG (fitted to that experiment's "
    "participants in the database)"
)


def demo(args: argparse.Namespace) -> int:
    """Train VI-TAMER on Loop-Maze with a scripted trainer on a virtual clock."""
    task = make_task(TaskSpec(episodic=args.episodic))
    learner = Learner(task, LearnerConfig(algorithm=args.algorithm, gamma=args.gamma), args.seed)
    good = optimal_actions(task)
    state, now, goals = task.start, 0.0, 0
    for step in range(args.steps):
        decision = learner.act(state, now)
        learner.step_shown(step, now)
        value = 1.0 if decision.action in good[state] else -1.0
        # 0.6 s after the move is drawn: with the 0.15–0.40 s delay, all credit is this move's
        learner.key_press(step, value, now + 0.6, step)
        reached = int(task.env_next[state, decision.action]) == task.goal
        goals += reached
        if reached or step % 50 == 0:
            print(f"step {step:3}  {ACTIONS[decision.action]:5}  goals {goals}")
        state = task.position_after(state, decision.action)
        now += seconds_to_next_step(reached)
    learner.finish(now)
    print(f"{goals} goals in {args.steps} steps; Ĥ updates {learner.reward_updates}")
    return 0


def serve(args: argparse.Namespace) -> int:
    """Run the study server (SQLite by default, with a ready demo study)."""
    import uvicorn

    from app.leases import seat_of
    from app.main import create_app, prepare_database
    from app.settings import Settings

    overrides = {
        k: v
        for k, v in {"host": args.host, "port": args.port, "database_url": args.db}.items()
        if v
    }
    settings = Settings(**overrides)
    # the app's own loggers (uvicorn configures only its own), at the same level
    logging.basicConfig(level=args.log_level.upper(), format="%(levelname)s: %(name)s: %(message)s")
    db = prepare_database(settings)
    db.dispose()
    print(f"Kermitbot study server on {settings.base_url}")
    print(f"Admin: {settings.base_url}/admin")
    if settings.local_links_notice:
        print(settings.local_links_notice)
    for notice in db.notices:
        print(notice)
    print(
        f"Demo study participant link: {settings.base_url}/study/demo?PROLIFIC_PID=demo-participant"
    )
    print(f"(or without a platform id: {settings.base_url}/study/demo)")
    uvicorn.run(
        create_app(settings, server_process=True, seat=seat_of(settings.port)),
        host=settings.host,
        port=settings.port,
        log_level=args.log_level,
        # messages are a few hundred bytes: compressing each costs more CPU than it saves
        ws_per_message_deflate=False,
        # a frame larger than the protocol allows is refused as it is read, never buffered
        ws_max_size=settings.max_frame_bytes,
    )
    return 0


def simulate(args: argparse.Namespace) -> int:
    """Run a whole experiment from a preset with simulated trainers, into the database."""
    from analysis.populations import population_named
    from app.maps import MapRefusedError
    from app.settings import Settings
    from kermitbot.simulation.study import SimulationError, simulate_experiment
    from kermitbot.study.database import Database, upgrade_schema

    url = args.db or Settings().database_url
    try:
        checked = read_map(args.map) if args.map else None
        chosen = checked.named_text if checked else None
        behaviour = read_behaviour(args, checked)
    except MapRefusedError as error:
        print(f"kermitbot simulate: {error}")
        return 2
    upgrade_schema(url)
    db = Database(url)
    try:
        slug, summaries = simulate_experiment(
            db,
            args.preset,
            args.per_condition,
            args.population,
            args.seed,
            args.slug,
            not args.quiet,
            args.workers,
            map_text=chosen,
            behaviour=behaviour,
            population=population_named(args.population, url),
        )
    except (SimulationError, KeyError, ValueError) as error:
        print(f"kermitbot simulate: {error}")
        return 2
    finally:
        db.dispose()
    window = summaries[0].window
    print(
        f"{'condition':12} {'n':>4} {'mean goals':>11} {'success':>8}  "
        f"(≥{window.threshold} goals in {window.describe()})"
    )
    for s in summaries:
        mean = sum(s.goals) / len(s.goals) if s.goals else 0.0
        rate = s.successes / s.participants if s.participants else 0.0
        print(f"{s.name:12} {s.participants:4} {mean:11.2f} {rate:8.0%}")
    print(slug)
    return 0


def bots(args: argparse.Namespace) -> int:
    """Drive simulated participants through a live server at real speed."""
    import asyncio

    from kermitbot.clients.bots import run_bots

    results = asyncio.run(
        run_bots(args.url, args.experiment, args.count, args.population, args.seed)
    )
    for r in results:
        status = f"completed, code {r.code}" if r.completed else f"failed: {r.error}"
        print(f"bot {r.index:3}: {status}; steps {r.steps}; presses {r.presses}")
    done = sum(r.completed for r in results)
    print(f"{done} of {len(results)} bots completed")
    return 0 if done == len(results) else 1


def loadtest(args: argparse.Namespace) -> int:
    """Many participants over real websockets from several processes; prints timing figures."""
    import json
    import secrets

    from kermitbot.clients.loadtest import run_loadtest

    run_id = secrets.token_hex(3)
    report = run_loadtest(
        args.url,
        args.experiment,
        args.participants,
        args.duration,
        args.processes,
        args.server_pid,
        run_id,
        args.ramp,
        args.settle,
    )
    e, a = report["step_interval_error_ms"], report["feedback_to_commit_ms"]
    intervals = report["step_intervals"]
    print(
        f"{args.participants} participants arriving over {report['ramp_s']:g} s, then "
        f"{args.settle:g} s to settle, {args.duration:g} s measured: {intervals} step intervals; "
        f"{report['training_when_measured']} participants were in training when the "
        "measurement began"
    )
    print(
        f"step-interval error vs {report['step_ms']:g} ms, as received: "
        f"p50 {e['p50']:.1f} ms, p99 {e['p99']:.1f} ms, max {e['max']:.1f} ms"
    )
    e = report["sent_interval_error_ms"]
    print(
        f"  as sent by the server: p50 {e['p50']:.1f} ms, p99 {e['p99']:.1f} ms, "
        f"max {e['max']:.1f} ms"
    )
    print(f"feedback to commit (ack): p50 {a['p50']:.1f} ms, p99 {a['p99']:.1f} ms")
    print(
        f"presses sent {report['presses_sent']}, lost {report['presses_lost']}, "
        f"duplicated {report['presses_duplicated']}"
    )
    if "server_cpu_percent" in report:
        cpu, rss = report["server_cpu_percent"], report["server_rss_mb"]
        processes = report["server_processes"]
        print(f"server CPU {cpu:.0f} % of a core, memory {rss:.0f} MB ({processes} processes)")
        print(f"server CPU per step sent: {report['server_cpu_us_per_step']:.0f} µs")
    print(f"load generator CPU {report['load_generator_cpu_percent']:.0f} % of a core")
    print(f"CPU stolen by the hypervisor: {report['stolen_cpu_percent']:.0f} % of the machine's")
    if report["failed_participants"]:
        print(f"{report['failed_participants']} failed, e.g. {report['failures'][:3]}")
    if args.json:
        print(json.dumps(report))
    return 0 if not report["failed_participants"] and not report["presses_lost"] else 1


def calibrate(args: argparse.Namespace) -> int:
    """Fit the crowd population to the papers' trainer behaviour; write docs/calibration.md."""
    from pathlib import Path

    from analysis.calibration import FIT_PER_CONDITION, FIT_SEED, main_calibrate

    if args.search:
        per_condition, seed = args.per_condition or FIT_PER_CONDITION, args.seed or FIT_SEED
    else:
        per_condition, seed = args.per_condition or 100, args.seed or 2
    main_calibrate(Path(args.out), per_condition, seed, args.workers, args.search)
    print(args.out)
    return 0


def replicate(args: argparse.Namespace) -> int:
    """Simulate every paper experiment at its sample sizes for K seeds: the replication table."""
    from pathlib import Path

    from analysis.populations import population_named
    from analysis.replication import replicate as run_replication
    from analysis.replication import write_replication

    try:
        population = population_named(args.population, args.db or _server_db())
        presets = args.preset or None
        replication = run_replication(
            population,
            args.seeds,
            **({"presets": presets} if presets else {}),
            workers=args.workers,
            base_seed=args.seed,
            progress=not args.quiet,
        )
    except (KeyError, ValueError) as error:
        print(f"kermitbot replicate: {error}")
        return 2
    for path in write_replication(replication, Path(args.out)):
        print(path)
    return 0


def fit_trainers(args: argparse.Namespace) -> int:
    """Fit trainer profiles to an experiment's participants; check them on held-out ones."""
    from analysis.data import DataError, load_from_db
    from analysis.populations import fitted_population_summary, held_out_check, trainer_logs

    try:
        logs = trainer_logs(load_from_db(args.db or _server_db(), args.experiment))
        print(fitted_population_summary(logs, args.experiment))
        if len(logs) >= 2:
            print(held_out_check(logs, repeats=args.repeats, seed=args.seed).markdown())
    except (DataError, ValueError) as error:
        print(f"kermitbot fit-trainers: {error}")
        return 2
    return 0


def _server_db() -> str:
    from app.settings import Settings

    return Settings().database_url


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="kermitbot", description=__doc__)
    commands = parser.add_subparsers(dest="command", required=True)
    p = commands.add_parser("demo", help=demo.__doc__)
    p.add_argument("--algorithm", choices=ALGORITHMS, default="vi")
    p.add_argument("--gamma", type=float, default=0.99)
    p.add_argument("--episodic", action="store_true")
    p.add_argument("--steps", type=int, default=300)
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(run=demo)
    p = commands.add_parser("serve", help=serve.__doc__)
    p.add_argument("--host", help="address to listen on (default 127.0.0.1)")
    p.add_argument("--port", type=int, help="port (default 8000)")
    p.add_argument("--db", help="SQLAlchemy database URL (default sqlite:///kermitbot.db)")
    p.add_argument("--log-level", default="info")
    p.set_defaults(run=serve)
    p = commands.add_parser("simulate", help=simulate.__doc__)
    p.add_argument("--preset", required=True, choices=sorted(PRESETS))
    p.add_argument("--per-condition", type=int, default=25)
    p.add_argument("--population", default="crowd", help=POPULATION_HELP)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--db", help="SQLAlchemy database URL (default: the server's)")
    p.add_argument("--slug", help="experiment slug (default sim-PRESET-POPULATION-sSEED)")
    p.add_argument("--workers", type=int, help="processes (default: every core)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--map", help="a map file of your own (default: the preset's map)")
    p.add_argument("--behaviour", help="a target behaviour file (agent/behaviours.py's format)")
    p.add_argument("--teach", help="with --behaviour: what participants teach, in a sentence")
    p.set_defaults(run=simulate)
    p = commands.add_parser("bots", help=bots.__doc__)
    p.add_argument("--url", required=True, help="the server, e.g. http://127.0.0.1:8000")
    p.add_argument("--experiment", required=True, help="experiment slug")
    p.add_argument("--count", type=int, default=1)
    p.add_argument("--population", default="crowd", choices=sorted(POPULATIONS))
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(run=bots)
    p = commands.add_parser("loadtest", help=loadtest.__doc__)
    p.add_argument(
        "--url", required=True, nargs="+", help="the server, or several sharing one database"
    )
    p.add_argument("--experiment", default="demo")
    p.add_argument("--participants", type=int, default=50)
    p.add_argument("--duration", type=float, default=30.0)
    p.add_argument("--processes", type=int, default=2)
    p.add_argument(
        "--ramp", type=float, help="seconds over which participants arrive (default N/20, ≤ 60)"
    )
    p.add_argument(
        "--settle",
        type=float,
        default=10.0,
        help="seconds after the last arrival before measuring (default 10)",
    )
    p.add_argument(
        "--server-pid",
        type=int,
        nargs="*",
        default=[],
        help="read the servers' CPU and memory from /proc",
    )
    p.add_argument("--json", action="store_true", help="also print the figures as JSON")
    p.set_defaults(run=loadtest)
    p = commands.add_parser("calibrate", help=calibrate.__doc__)
    p.add_argument("--out", default="docs/calibration.md")
    p.add_argument(
        "--per-condition", type=int, help="trainers per γ (default 100; 40 with --search)"
    )
    p.add_argument("--seed", type=int, help="default 2; 1 with --search")
    p.add_argument("--workers", type=int, help="processes (default: every core)")
    p.add_argument(
        "--search",
        action="store_true",
        help="search the grid for the best fit (minutes) instead of measuring the built-in one",
    )
    p.set_defaults(run=calibrate)
    p = commands.add_parser("replicate", help=replicate.__doc__)
    p.add_argument("--population", default="crowd", help=POPULATION_HELP)
    p.add_argument("--seeds", type=int, default=10, help="replications of each experiment")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument(
        "--preset", action="append", choices=sorted(PRESETS), help="only these (repeatable)"
    )
    p.add_argument("--seed", type=int, default=0, help="base seed")
    p.add_argument("--workers", type=int, help="processes (default: every core)")
    p.add_argument("--db", help="database of a fitted population (default: the server's)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(run=replicate)
    p = commands.add_parser("fit-trainers", help=fit_trainers.__doc__)
    p.add_argument("experiment", help="experiment slug")
    p.add_argument("--db", help="SQLAlchemy database URL (default: the server's)")
    p.add_argument("--repeats", type=int, default=5, help="simulated trainers per held-out one")
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(run=fit_trainers)
    p = commands.add_parser("admin", help=admin.__doc__)
    p.add_argument("action", choices=("create-user", "set-password"))
    p.add_argument("username")
    p.add_argument("--db", help="SQLAlchemy database URL (default: the server's)")
    p.add_argument(
        "--password-stdin", action="store_true", help="read the password from standard input"
    )
    p.set_defaults(run=admin)

    p = commands.add_parser("map", help=map_check.__doc__)
    p.add_argument("action", choices=("check",))
    p.add_argument("file", help="a map in the text format of agent/maps/")
    p.add_argument("--name", help="the map's name (default: the file's)")
    p.set_defaults(run=map_check)

    p = commands.add_parser("experiment", help=experiment.__doc__)
    p.add_argument("action", choices=("create",))
    p.add_argument("slug", help="the experiment's slug (its link is /study/SLUG)")
    p.add_argument("--preset", required=True, choices=sorted(PRESETS))
    p.add_argument("--map", help="a map file of your own (default: the preset's map)")
    p.add_argument("--name", help="the experiment's name (default: the preset's title)")
    p.add_argument("--target", type=int, default=25, help="participants per condition")
    p.add_argument("--behaviour", help="a target behaviour file (agent/behaviours.py's format)")
    p.add_argument("--teach", help="with --behaviour: what participants teach, in a sentence")
    p.add_argument("--db", help="SQLAlchemy database URL (default: the server's)")
    p.set_defaults(run=experiment)
    return parser


def read_new_password(from_stdin: bool) -> str:
    """From standard input (one line, for scripts) or typed twice without echo; never an
    argument, which other users of the machine could read in the process list."""
    import getpass
    import sys

    if from_stdin:
        return sys.stdin.readline().rstrip("\r\n")
    password = getpass.getpass("New password: ")
    if getpass.getpass("Again: ") != password:
        raise ValueError("the two passwords differ")
    return password


def admin(args: argparse.Namespace) -> int:
    """Admin accounts: create one, or set the password of one (a lost password)."""
    from app.admin.accounts import AccountError, create_user, set_password
    from app.settings import Settings
    from kermitbot.study.database import Database, upgrade_schema

    url = args.db or Settings().database_url
    try:
        password = read_new_password(args.password_stdin)
        upgrade_schema(url)
        db = Database(url)
        try:
            with db.transaction() as session:
                if args.action == "create-user":
                    create_user(session, args.username, password)
                    print(f"admin {args.username!r} created")
                else:
                    ended = set_password(session, args.username, password)
                    print(f"password of {args.username!r} set; {ended} open session(s) ended")
        finally:
            db.dispose()
    except (AccountError, ValueError) as error:
        print(f"kermitbot admin: {error}")
        return 2
    return 0


def read_map(path: str, name: str | None = None) -> CheckedMap:
    """A map file, checked; its name is the file's unless given."""
    from pathlib import Path

    from app.maps import check_map

    file = Path(path)
    return check_map(name or file.stem.lower(), file.read_text(encoding="utf-8"))


def read_behaviour(args: argparse.Namespace, chosen: CheckedMap | None) -> TargetBehaviour | None:
    """The target behaviour of ``--behaviour FILE --teach SENTENCE``, on the chosen map."""
    from pathlib import Path

    from app.maps import check_behaviour

    if not args.behaviour:
        return None
    file = Path(args.behaviour)
    grid = chosen.grid if chosen else None
    return check_behaviour(file.read_text(encoding="utf-8"), args.teach or "", grid, file.stem)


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


def experiment(args: argparse.Namespace) -> int:
    """Create an experiment from a preset, on its map or on a map file of your own."""
    from app.maps import MapRefusedError
    from app.settings import Settings
    from kermitbot.study.database import Database, upgrade_schema
    from kermitbot.study.experiments import create_from_preset

    url = args.db or Settings().database_url
    try:
        checked = read_map(args.map) if args.map else None
        chosen = checked.named_text if checked else None
        behaviour = read_behaviour(args, checked)
        upgrade_schema(url)
        db = Database(url)
        try:
            with db.transaction() as session:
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
        finally:
            db.dispose()
    except MapRefusedError as error:
        print(f"kermitbot experiment: the map is not usable: {error}")
        return 2
    except ValueError as error:
        print(f"kermitbot experiment: {error}")
        return 2
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    result: int = args.run(args)
    return result
