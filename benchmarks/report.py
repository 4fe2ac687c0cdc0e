"""`analysis report` at scale: wall time and peak memory at 1,000 and 10,000 participants.

Run: ``python benchmarks/report.py [--sizes 1000 10000] [--postgres URL] [--base 40]``.

The experiment is simulated: ``--base`` trainers per condition of ``continuing-task`` (crowd
population) are simulated once into a database, then copied in SQL, with new ids, tokens and
worker hashes, until the experiment has each size of participants (a copy is a new
participant with the same log). Each report runs in a fresh process (with heat maps and
post-training tests, as an analyst runs it), which prints its own time and peak resident
memory (``ru_maxrss``). SQLite always; PostgreSQL too with ``--postgres``.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
import uuid
from pathlib import Path
from typing import Any

from sqlalchemy import Engine, Table, create_engine, func, insert, literal, select, text

from kermitbot.simulation.study import simulate_experiment
from kermitbot.study.database import Database, upgrade_schema
from kermitbot.study.models import (
    Assignment,
    Condition,
    Credit,
    Experiment,
    Participant,
    Press,
    Run,
    SessionEvent,
    Step,
    SurveyAnswer,
)

PRESET = "continuing-task"
MEASURE = """
import json, resource, sys, time, tempfile
from analysis.analyze import analyze
from analysis.data import load_from_db
from analysis.report import write_report
began = time.perf_counter()
tables = load_from_db(sys.argv[1], sys.argv[2], for_analysis=True)
loaded = time.perf_counter() - began
analysis = analyze(tables, include_simulated=True)
analysed = time.perf_counter() - began
with tempfile.TemporaryDirectory() as out:
    write_report(analysis, __import__("pathlib").Path(out))
total = time.perf_counter() - began
print(json.dumps({"load_s": loaded, "analyse_s": analysed - loaded, "total_s": total,
    "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""

COPIED = (Participant, Assignment, Run, Step, Press, Credit, SessionEvent, SurveyAnswer)


def copy_experiment(engine: Engine, source: str, slug: str, copies: int) -> int:
    """A new experiment ``slug`` holding ``copies`` copies of every participant of
    ``source`` (with their runs and logs); returns its number of participants."""
    with engine.begin() as db:
        src = db.execute(select(Experiment.__table__).where(Experiment.slug == source)).one()
        top: dict[Any, int] = {
            m: db.scalar(select(func.max(m.id))) or 0 for m in (Experiment, Condition, *COPIED)
        }
        experiment_id = top[Experiment] + 1
        row = dict(src._mapping)
        db.execute(insert(Experiment).values({**row, "id": experiment_id, "slug": slug}))
        conditions = db.execute(
            select(Condition.__table__).where(Condition.experiment_id == src.id)
        ).all()
        condition_offset = top[Condition]
        for c in conditions:
            values = dict(c._mapping)
            values.update(id=c.id + condition_offset, experiment_id=experiment_id)
            db.execute(insert(Condition).values(values))
        participants = select(Participant.id).where(Participant.experiment_id == src.id)
        runs = select(Run.id).where(Run.participant_id.in_(participants))
        for k in range(copies):

            def offset(model: Any, k: int = k) -> int:
                return (k + 1) * top[model]

            copies_of: tuple[tuple[Any, Any, dict[str, Any]], ...] = (
                (Participant, Participant.experiment_id == src.id, {
                    "id": Participant.id + offset(Participant),
                    "experiment_id": literal(experiment_id),
                    "condition_id": Participant.condition_id + condition_offset,
                    "token": func.substr(Participant.token, 1, 48) + f"-{slug}-{k}",
                    "worker_hash": func.substr(Participant.worker_hash, 1, 48) + f"-{k}",
                }),
                (Assignment, Assignment.experiment_id == src.id, {
                    "id": Assignment.id + offset(Assignment),
                    "participant_id": Assignment.participant_id + offset(Participant),
                    "experiment_id": literal(experiment_id),
                    "condition_id": Assignment.condition_id + condition_offset,
                }),
                (Run, Run.id.in_(runs), {
                    "id": Run.id + offset(Run),
                    "participant_id": Run.participant_id + offset(Participant),
                    "condition_id": Run.condition_id + condition_offset,
                }),
                (Step, Step.run_id.in_(runs), {
                    "id": Step.id + offset(Step), "run_id": Step.run_id + offset(Run),
                }),
                (Press, Press.run_id.in_(runs), {
                    "id": Press.id + offset(Press), "run_id": Press.run_id + offset(Run),
                }),
                (Credit, Credit.run_id.in_(runs), {
                    "id": Credit.id + offset(Credit), "run_id": Credit.run_id + offset(Run),
                }),
                (SessionEvent, SessionEvent.participant_id.in_(participants), {
                    "id": SessionEvent.id + offset(SessionEvent),
                    "participant_id": SessionEvent.participant_id + offset(Participant),
                    "run_id": SessionEvent.run_id + offset(Run),
                }),
                (SurveyAnswer, SurveyAnswer.participant_id.in_(participants), {
                    "id": SurveyAnswer.id + offset(SurveyAnswer),
                    "participant_id": SurveyAnswer.participant_id + offset(Participant),
                }),
            )  # fmt: skip
            for model, where, changes in copies_of:
                table: Table = model.__table__
                columns = [c.name for c in table.columns]
                chosen = [changes.get(c, table.c[c]).label(c) for c in columns]
                db.execute(insert(table).from_select(columns, select(*chosen).where(where)))
        if engine.dialect.name == "postgresql":
            for each in (Experiment, Condition, *COPIED):
                name = each.__tablename__
                db.execute(
                    text(
                        f"SELECT setval(pg_get_serial_sequence('{name}', 'id'), max(id)) "
                        f"FROM {name}"
                    )
                )
        count = db.scalar(
            select(func.count())
            .select_from(Participant)
            .where(Participant.experiment_id == experiment_id)
        )
    return int(count or 0)


def measure(url: str, slug: str) -> dict[str, float]:
    done = subprocess.run(
        [sys.executable, "-c", MEASURE, url, slug], capture_output=True, text=True, check=True
    )
    figures: dict[str, float] = json.loads(done.stdout.strip().splitlines()[-1])
    return figures


def bench(url: str, label: str, sizes: list[int], base: int, seed: int) -> None:
    upgrade_schema(url)
    db = Database(url)
    began = time.perf_counter()
    tag = uuid.uuid4().hex[:6]  # fresh slugs: a PostgreSQL database may hold earlier runs
    source, _ = simulate_experiment(
        db, PRESET, base, "crowd", seed, slug=f"bench-source-{tag}", progress=False
    )
    db.dispose()
    print(f"{label}: simulated {base * 5} participants in {time.perf_counter() - began:.0f} s")
    engine = create_engine(url)
    for size in sizes:
        copies = -(-size // (base * 5))
        began = time.perf_counter()
        slug = f"bench-{tag}-{size}"
        participants = copy_experiment(engine, source, slug, copies)
        with engine.connect() as connection:
            steps = connection.scalar(
                select(func.count()).select_from(Step).join(Run).join(Participant).join(Experiment)
                .where(Experiment.slug == slug)
            )  # fmt: skip
        made = time.perf_counter() - began
        figures = measure(url, slug)
        print(
            f"  {participants:6d} participants, {steps:9,d} step rows (copied in {made:.0f} s): "
            f"report {figures['total_s']:6.1f} s (load {figures['load_s']:.1f} s, analyse "
            f"{figures['analyse_s']:.1f} s), peak {figures['peak_mb']:6.0f} MB"
        )
    engine.dispose()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[1000, 10000])
    parser.add_argument("--base", type=int, default=40, help="simulated trainers per condition")
    parser.add_argument("--postgres", help="also on this PostgreSQL URL (a scratch database)")
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        bench(f"sqlite:///{Path(folder) / 'bench.db'}", "SQLite", args.sizes, args.base, args.seed)
    if args.postgres:
        bench(args.postgres, "PostgreSQL", args.sizes, args.base, args.seed)


if __name__ == "__main__":
    main()
