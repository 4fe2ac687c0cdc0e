"""Acknowledged against stored under faults: bots train on a real server while the database
fails under them, and every press and "shown" report the server acknowledged is looked up.

Faults, each on a fresh database with ``--bots`` bots (`kermitbot/clients/bots.py`) training runs of
``--steps`` steps at 100 ms:

* ``presses-fail``: every insert into ``presses`` fails for ``--fail-s`` seconds (a trigger
  that raises, standing in for a full disk or a lock timeout);
* ``steps-fail``: every insert into ``steps`` fails for ``--fail-s`` seconds;
* ``long-lock``: another connection holds the database's write lock for ``--lock-s`` seconds
  (beyond the server's busy timeout of 30 s);
* ``sigkill``: the server is killed (SIGKILL) ``--kills`` times and restarted on its port.

Printed per fault: presses and "shown" reports acknowledged to the bots, how many of them
are stored, how many training runs finished with every step once, and the bots' reconnects.

``--soak CYCLES``: the long mode instead. ``--bots`` participants train at once, all the
time (as one finishes, a new one starts in its place), while the server is killed (SIGKILL)
and restarted ``CYCLES`` times, ``--soak-up-s`` seconds after it is back each time. Printed:
participants finished, acknowledged against stored, duplicated rows, runs with every step
once, and the longest a participant waited for a step.

Run: ``python benchmarks/faults.py [--faults presses-fail steps-fail long-lock sigkill]
[--postgres]``, or ``python benchmarks/faults.py --soak 200 --bots 100 [--postgres]``.
"""

from __future__ import annotations

import argparse
import asyncio
import sqlite3
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path

# for the tests' server helpers
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from sqlalchemy import create_engine, select, text

from agent.config import LearnerConfig
from agent.engine import RunSpec, StopRule
from agent.gridworld import TaskSpec
from agent.presets import ConditionSpec
from app.main import prepare_database
from app.settings import Settings
from kermitbot.clients.bots import Bot, BotResult, run_bots
from kermitbot.harness.live_server import (
    free_port,
    output_of,
    start_server,
    stop_server,
    wait_for_port,
)
from kermitbot.study.experiments import create_experiment
from kermitbot.study.models import Participant, Press, Run, Step

FAULTS = ("presses-fail", "steps-fail", "long-lock", "sigkill")
SERVER = "postgresql+psycopg://postgres@127.0.0.1:5432"


def sqlite_triggers(path: str) -> None:
    with sqlite3.connect(path) as db:
        db.execute("CREATE TABLE IF NOT EXISTS fault (target TEXT PRIMARY KEY)")
        for table in ("presses", "steps"):
            db.execute(
                f"CREATE TRIGGER IF NOT EXISTS fail_{table} BEFORE INSERT ON {table} "
                f"WHEN EXISTS (SELECT 1 FROM fault WHERE target = '{table}') "
                "BEGIN SELECT RAISE(ABORT, 'injected fault'); END"
            )


def postgres_triggers(url: str) -> None:
    engine = create_engine(url)
    with engine.begin() as db:
        db.execute(text("CREATE TABLE IF NOT EXISTS fault (target TEXT PRIMARY KEY)"))
        db.execute(
            text(
                "CREATE OR REPLACE FUNCTION injected_fault() RETURNS trigger AS $$ BEGIN "
                "IF EXISTS (SELECT 1 FROM fault WHERE target = TG_TABLE_NAME) THEN "
                "RAISE EXCEPTION 'injected fault'; END IF; RETURN NEW; END $$ LANGUAGE plpgsql"
            )
        )
        for table in ("presses", "steps"):
            db.execute(text(f"DROP TRIGGER IF EXISTS fail_{table} ON {table}"))
            db.execute(
                text(
                    f"CREATE TRIGGER fail_{table} BEFORE INSERT ON {table} "
                    "FOR EACH ROW EXECUTE FUNCTION injected_fault()"
                )
            )
    engine.dispose()


def set_fault(url: str, target: str | None) -> None:
    engine = create_engine(url)
    with engine.begin() as db:
        db.execute(text("DELETE FROM fault"))
        if target is not None:
            db.execute(text("INSERT INTO fault (target) VALUES (:t)"), {"t": target})
    engine.dispose()


def hold_write_lock(url: str, seconds: float) -> None:
    engine = create_engine(url)
    with engine.connect() as db:
        if url.startswith("sqlite"):
            db.exec_driver_sql("BEGIN EXCLUSIVE")
        else:
            db.exec_driver_sql("BEGIN")
            db.exec_driver_sql("LOCK TABLE steps IN EXCLUSIVE MODE")  # one: no deadlock
        time.sleep(seconds)
        db.exec_driver_sql("ROLLBACK")
    engine.dispose()


def fresh_postgres() -> str:
    """A database of its own (``kermitbot_faults``), made afresh."""
    engine = create_engine(f"{SERVER}/test", isolation_level="AUTOCOMMIT")
    with engine.connect() as db:
        db.execute(text("DROP DATABASE IF EXISTS kermitbot_faults WITH (FORCE)"))
        db.execute(text("CREATE DATABASE kermitbot_faults"))
    engine.dispose()
    return f"{SERVER}/kermitbot_faults"


def stored(url: str, results: list[BotResult], steps: int) -> tuple[int, int, int]:
    """(acknowledged, of them stored, training runs complete with each step once)."""
    db = prepare_database(Settings(database_url=url))
    acknowledged = found = complete = 0
    with db.session() as session:
        for result in results:
            participant = session.scalar(
                select(Participant).where(Participant.token == result.token)
            )
            if participant is None:
                continue
            runs = {
                r.phase: r
                for r in session.scalars(select(Run).where(Run.participant_id == participant.id))
            }
            ids = [r.id for r in runs.values()]
            presses = set(session.scalars(select(Press.seq).where(Press.run_id.in_(ids))))
            shown = {
                (phase, index)
                for phase, run in runs.items()
                for index in session.scalars(
                    select(Step.index).where(Step.run_id == run.id, Step.shown_time.is_not(None))
                )
            }
            for key in result.acknowledged:
                acknowledged += 1
                kind, *rest = key.split(":")
                found += (
                    int(rest[0]) in presses if kind == "press" else (rest[0], int(rest[1])) in shown
                )
            training = runs.get("training")
            if training is not None and training.end_reason == "steps":
                indexes = list(
                    session.scalars(
                        select(Step.index).where(Step.run_id == training.id).order_by(Step.index)
                    )
                )
                complete += indexes == list(range(steps))
    db.dispose()
    return acknowledged, found, complete


def run_fault(fault: str, url: str, bots: int, steps: int, args: argparse.Namespace) -> str:
    db = prepare_database(Settings(database_url=url))
    condition = ConditionSpec(
        "vi", RunSpec(TaskSpec(), LearnerConfig(gamma=0.99), StopRule(steps, None))
    )
    with db.transaction() as session:
        create_experiment(session, "faults", [condition], name="Faults", completion_code="OK")
    db.dispose()
    if url.startswith("sqlite"):
        sqlite_triggers(url.removeprefix("sqlite:///"))
    else:
        postgres_triggers(url)
    port = free_port()
    env = {"step_ms": "100", "episode_end_pause_ms": "125", "practice_steps": "5"}

    def server_up() -> object:
        process = start_server(url, port, **env)
        wait_for_port(process, port, timeout=60)
        return process

    server = [server_up()]
    results: list[BotResult] = []
    base = f"http://127.0.0.1:{port}"
    runner = threading.Thread(
        target=lambda: results.extend(
            asyncio.run(run_bots(base, "faults", bots, seed=5, stagger_s=0.1, reconnect_for=120))
        )
    )
    runner.start()
    time.sleep(args.warm_s)  # everyone in training
    inject: dict[str, Callable[[], None]] = {
        "presses-fail": lambda: fail_for(url, "presses", args.fail_s),
        "steps-fail": lambda: fail_for(url, "steps", args.fail_s),
        "long-lock": lambda: hold_write_lock(url, args.lock_s),
        "sigkill": lambda: kill_and_restart(server, server_up, args.kills),
    }
    inject[fault]()
    runner.join(timeout=600)
    log = output_of(server[0])  # type: ignore[arg-type]
    stop_server(server[0])  # type: ignore[arg-type]
    # evidence that the fault reached the server: its logged write failures
    seen = sum(log.count(mark) for mark in ("injected fault", "database is locked", "timeout"))
    acknowledged, found, complete = stored(url, results, steps)
    finished = sum(r.completed for r in results)
    errors = [r.error for r in results if r.error]
    reconnects = sum(r.reconnects for r in results)
    return (
        f"{fault:15} | {acknowledged:6} | {found:6} | {acknowledged - found:4} | "
        f"{complete:3} of {bots} | {finished:3} | {reconnects:4} | {len(errors)} | {seen}"
    )


def fail_for(url: str, table: str, seconds: float) -> None:
    set_fault(url, table)
    time.sleep(seconds)
    set_fault(url, None)


def kill_and_restart(server: list[object], server_up: Callable[[], object], kills: int) -> None:
    for _ in range(kills):
        process = server[0]
        process.kill()  # type: ignore[attr-defined]
        stop_server(process)  # type: ignore[arg-type]
        server[0] = server_up()
        time.sleep(3.0)


def duplicates(url: str) -> int:
    """Rows stored twice: a step index or a press number twice in one run (the schema's
    unique keys forbid both; counted, not assumed)."""
    engine = create_engine(url)
    with engine.connect() as db:
        found = 0
        for table, key in (("steps", "index"), ("presses", "seq")):
            column = f'"{key}"'
            found += db.execute(
                text(
                    f"SELECT COUNT(*) FROM (SELECT run_id, {column} FROM {table} "
                    f"GROUP BY run_id, {column} HAVING COUNT(*) > 1) AS twice"
                )
            ).scalar_one()
    engine.dispose()
    return found


def soak(url: str, args: argparse.Namespace) -> str:
    """``args.bots`` participants at all times while the server is killed ``args.soak``
    times; the line of figures."""
    condition = ConditionSpec(
        "vi", RunSpec(TaskSpec(), LearnerConfig(gamma=0.99), StopRule(args.steps, None))
    )
    db = prepare_database(Settings(database_url=url))
    with db.transaction() as session:
        create_experiment(
            session,
            "soak",
            [condition],
            name="Soak",
            completion_code="OK",
            target_per_condition=1_000_000,
        )
    db.dispose()
    port = free_port()
    env = {"step_ms": str(args.step_ms), "practice_steps": "5"}

    def server_up() -> object:
        process = start_server(url, port, **env)
        wait_for_port(process, port, timeout=60)
        return process

    server = [server_up()]
    base = f"http://127.0.0.1:{port}"
    results: list[BotResult] = []
    stop = threading.Event()

    async def crowd() -> None:
        async def lane(lane_index: int) -> None:
            await asyncio.sleep(lane_index * 0.05)
            started = 0
            while not stop.is_set():
                index = lane_index * 100_000 + started
                bot = Bot(base, "soak", index, "crowd", seed=7, reconnect_for=300)
                results.append(await bot.run())
                started += 1

        await asyncio.gather(*(lane(i) for i in range(args.bots)))

    runner = threading.Thread(target=lambda: asyncio.run(crowd()))
    runner.start()
    began = time.monotonic()
    time.sleep(args.warm_s)
    restarts: list[float] = []
    for cycle in range(args.soak):
        process = server[0]
        process.kill()  # type: ignore[attr-defined]
        stop_server(process)  # type: ignore[arg-type]
        down = time.monotonic()
        server[0] = server_up()
        restarts.append(time.monotonic() - down)
        if (cycle + 1) % 10 == 0:
            print(
                f"  {cycle + 1} kills, {len(results)} participants finished, "
                f"{time.monotonic() - began:.0f} s",
                file=sys.stderr,
                flush=True,
            )
        time.sleep(args.soak_up_s)
    stop.set()
    runner.join(timeout=900)
    stop_server(server[0])  # type: ignore[arg-type]
    acknowledged, found, complete = stored(url, results, args.steps)
    finished = sum(r.completed for r in results)
    errors = [r.error for r in results if r.error]
    longest = max((r.longest_wait_s for r in results), default=0.0)
    restarts.sort()
    return (
        f"{args.soak} kills in {time.monotonic() - began:.0f} s | {len(results)} participants, "
        f"{finished} finished, {len(errors)} errors | acknowledged {acknowledged}, stored "
        f"{found}, lost {acknowledged - found} | duplicated rows {duplicates(url)} | "
        f"{complete} training runs with every step once | longest wait for a step "
        f"{longest:.1f} s | restart median {restarts[len(restarts) // 2]:.1f} s, "
        f"longest {restarts[-1]:.1f} s" + (f"\nfirst errors: {errors[:3]}" if errors else "")
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--faults", nargs="+", choices=FAULTS, default=list(FAULTS))
    parser.add_argument("--postgres", action="store_true")
    parser.add_argument("--bots", type=int, default=20)
    parser.add_argument("--steps", type=int, default=250)
    parser.add_argument("--warm-s", type=float, default=12.0)
    parser.add_argument("--fail-s", type=float, default=3.0)
    parser.add_argument("--lock-s", type=float, default=35.0)
    parser.add_argument("--kills", type=int, default=3)
    parser.add_argument("--soak", type=int, metavar="CYCLES", help="the long mode (above)")
    parser.add_argument("--soak-up-s", type=float, default=3.0)
    parser.add_argument("--step-ms", type=int, default=100, help="the soak's step period")
    args = parser.parse_args()
    if args.soak:
        with tempfile.TemporaryDirectory() as folder:
            url = fresh_postgres() if args.postgres else f"sqlite:///{Path(folder) / 's.db'}"
            print(
                f"{'PostgreSQL' if args.postgres else 'SQLite'}, soak: {args.bots} participants "
                f"at a time, {args.steps}-step training runs at {args.step_ms} ms"
            )
            print(soak(url, args), flush=True)
        return
    print(
        f"{'PostgreSQL' if args.postgres else 'SQLite'}, {args.bots} bots, "
        f"{args.steps}-step training runs at 100 ms"
    )
    print(
        "fault           | acknowledged | stored | lost | runs complete | finished | "
        "reconnects | errors | write failures logged"
    )
    for fault in args.faults:
        with tempfile.TemporaryDirectory() as folder:
            url = fresh_postgres() if args.postgres else f"sqlite:///{Path(folder) / 'f.db'}"
            print(run_fault(fault, url, args.bots, args.steps, args), flush=True)


if __name__ == "__main__":
    main()
