"""An experiment's rows, from the database or from an ``analysis export`` folder.

Both sources give the same ``Tables``: for each table, a list of row dicts with Python
values, so everything downstream is the same whichever the data came from. The export is
one CSV file per table (``docs/export.md``): a header of column names, empty cells for
NULL, JSON columns as JSON text, booleans as ``true``/``false``, times as ISO 8601.
"""

from __future__ import annotations

import csv
import json
from collections.abc import Callable
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np
from sqlalchemy import (
    JSON,
    Boolean,
    Connection,
    DateTime,
    Double,
    Engine,
    Integer,
    Table,
    Text,
    case,
    cast,
    create_engine,
    func,
    select,
)

from analysis.logs import IntArray, RunLog, RunLogs, histogram_median, int_array
from kermitbot.study.models import (
    Assignment,
    Base,
    Condition,
    Credit,
    Experiment,
    Participant,
    Press,
    Refusal,
    Run,
    SessionEvent,
    Step,
    SurveyAnswer,
)

Row = dict[str, Any]
TABLES = (
    "experiments",
    "conditions",
    "participants",
    "assignments",
    "runs",
    "steps",
    "presses",
    "credits",
    "session_events",
    "survey_answers",
    "refusals",
)
DERIVED_PARTICIPANT_COLUMNS = ("earlier_participations",)
"""Added by the loader: how many times this worker took part before (any experiment)."""


class DataError(ValueError):
    pass


@dataclass
class Tables:
    """An experiment's rows by table. Loaded for analysis (``load_from_db(...,
    for_analysis=True)``), the step and press logs are per-run summaries only (``logs``), a
    run's whole rows are fetched when asked for (``run_rows``), and a run's final snapshot
    is its JSON text (``final_snapshot_text``), parsed only where an agent is tested."""

    rows: dict[str, list[Row]]
    logs: RunLogs | None = None
    fetch_run_rows: Callable[[int], tuple[list[Row], list[Row]]] | None = None

    def __getitem__(self, name: str) -> list[Row]:
        if name not in self.rows:
            raise DataError(f"the {name} rows were not loaded (loaded for analysis only)")
        return self.rows[name]

    @property
    def experiment(self) -> Row:
        return self.rows["experiments"][0]

    def run_logs(self) -> RunLogs:
        if self.logs is None:
            self.logs = RunLogs.from_rows(self.rows["steps"], self.rows["presses"])
        return self.logs

    def run_rows(self, run_id: int) -> tuple[list[Row], list[Row]]:
        """A run's whole step rows and press rows (auto-repeats included), in order."""
        if self.fetch_run_rows is not None:
            return self.fetch_run_rows(run_id)
        return (
            [s for s in self.rows["steps"] if s["run_id"] == run_id],
            [f for f in self.rows["presses"] if f["run_id"] == run_id],
        )


def table(name: str) -> Table:
    found = Base.metadata.tables[name]
    return found


ANALYSIS_SKIPS = ("steps", "presses", "credits")
"""Tables an analysis load leaves out as rows: steps and presses come as columns
(``analysis.logs``); credits are not analysed."""


def joined(engine: Engine, value: Any, when: Any) -> Any:
    """The values (integers) of a group's rows where ``when`` holds, as one text of
    comma-separated numbers (NULL if none), in the database's own aggregate."""
    picked = case((when, value))
    if engine.dialect.name == "postgresql":
        return func.string_agg(cast(picked, Text), ",")
    return func.group_concat(picked)


def numbers(text: str | None) -> IntArray:
    """The numbers of a ``joined`` text, ascending."""
    return np.sort(np.array(text.split(","), dtype=np.int64)) if text else int_array(())


def load_logs(db: Connection, runs: Any) -> RunLogs:
    """Each run's ``RunLog``, aggregated by the database in two passes over the logs in
    index order (one per table); a run whose steps did not all do the same number of TD
    updates (aVI-TAMER) gets its median from a histogram read separately."""
    engine = db.engine
    steps = db.execute(
        select(
            Step.run_id,
            func.count(),
            func.min(Step.td_updates),
            func.max(Step.td_updates),
            joined(engine, Step.index, Step.goal),
            joined(engine, Step.index, Step.pit),
        )
        .where(Step.run_id.in_(runs))
        .group_by(Step.run_id)
    ).all()
    presses = {
        row[0]: row[1:]
        for row in db.execute(
            select(
                Press.run_id,
                func.count(),
                joined(engine, Press.step_on_screen, Press.value > 0),
                joined(engine, Press.step_on_screen, Press.value < 0),
            )
            .where(Press.run_id.in_(runs), Press.auto_repeat.is_(False))
            .group_by(Press.run_id)
        )
    }
    varied = [row[0] for row in steps if row[2] != row[3]]
    medians: dict[int, float] = {}
    if varied:
        histogram: dict[int, tuple[list[float], list[int]]] = {}
        for run, updates, count in db.execute(
            select(Step.run_id, Step.td_updates, func.count())
            .where(Step.run_id.in_(varied))
            .group_by(Step.run_id, Step.td_updates)
        ):
            values, counts = histogram.setdefault(run, ([], []))
            values.append(float(updates))
            counts.append(int(count))
        medians = {
            run: histogram_median(np.array(v), np.array(c, dtype=np.int64))
            for run, (v, c) in histogram.items()
        }
    logs = {}
    for run, count, low, _, goals, pits in steps:
        n_presses, positive, negative = presses.get(run, (0, None, None))
        logs[run] = RunLog(
            int(count),
            numbers(goals),
            numbers(pits),
            medians.get(run, float(low)),
            int(n_presses),
            numbers(positive),
            numbers(negative),
        )
    return RunLogs(logs)


def run_rows_from(source: str | Engine) -> Callable[[int], tuple[list[Row], list[Row]]]:
    def fetch(run_id: int) -> tuple[list[Row], list[Row]]:
        engine = create_engine(source) if isinstance(source, str) else source
        try:
            with engine.connect() as db:
                steps = db.execute(
                    select(Step.__table__).where(Step.run_id == run_id).order_by(Step.index)
                ).mappings()
                step_rows = [dict(r) for r in steps]
                presses = db.execute(
                    select(Press.__table__).where(Press.run_id == run_id).order_by(Press.seq)
                ).mappings()
                return step_rows, [dict(r) for r in presses]
        finally:
            if isinstance(source, str):
                engine.dispose()

    return fetch


def load_from_db(source: str | Engine, slug: str, for_analysis: bool = False) -> Tables:
    """One experiment's rows, from a database URL (connected for this load) or an engine of
    the caller's (the server's own). ``for_analysis``: the step and press logs as the
    columns the metrics read, credits left out (what ``analysis report`` needs, in a small
    fraction of the memory)."""
    engine = create_engine(source) if isinstance(source, str) else source
    try:
        with engine.connect() as db:
            experiment = (
                db.execute(select(Experiment.__table__).where(Experiment.slug == slug))
                .mappings()
                .first()
            )
            if experiment is None:
                known = db.scalars(select(Experiment.slug)).all()
                raise DataError(
                    f"no experiment {slug!r}; experiments: {', '.join(known) or 'none'}"
                )
            eid = experiment["id"]
            participants = select(Participant.id).where(Participant.experiment_id == eid)
            runs = select(Run.id).where(Run.participant_id.in_(participants))

            def rows(statement: Any) -> list[Row]:
                return [dict(r) for r in db.execute(statement).mappings()]

            before = Participant.__table__.alias("earlier")
            earlier = (
                select(func.count())
                .select_from(before)
                .where(
                    before.c.worker_hash == Participant.worker_hash, before.c.id < Participant.id
                )
                .scalar_subquery()
            )
            statements = {
                "experiments": None,
                "conditions": (
                    select(Condition.__table__)
                    .where(Condition.experiment_id == eid)
                    .order_by(Condition.id)
                ),
                "participants": (
                    select(Participant.__table__, earlier.label("earlier_participations"))
                    .where(Participant.experiment_id == eid)
                    .order_by(Participant.id)
                ),
                "assignments": (
                    select(Assignment.__table__)
                    .where(Assignment.experiment_id == eid)
                    .order_by(Assignment.id)
                ),
                "runs": (
                    select(
                        *(c for c in Run.__table__.c if c.name != "final_snapshot"),
                        cast(Run.final_snapshot, Text).label("final_snapshot_text"),
                    )
                    if for_analysis
                    else select(Run.__table__)
                )
                .where(Run.id.in_(runs))
                .order_by(Run.id),
                "steps": (
                    select(Step.__table__)
                    .where(Step.run_id.in_(runs))
                    .order_by(Step.run_id, Step.index)
                ),
                "presses": (
                    select(Press.__table__)
                    .where(Press.run_id.in_(runs))
                    .order_by(Press.run_id, Press.seq)
                ),
                "credits": (
                    select(Credit.__table__).where(Credit.run_id.in_(runs)).order_by(Credit.id)
                ),
                "session_events": (
                    select(SessionEvent.__table__)
                    .where(SessionEvent.participant_id.in_(participants))
                    .order_by(SessionEvent.id)
                ),
                "survey_answers": (
                    select(SurveyAnswer.__table__)
                    .where(SurveyAnswer.participant_id.in_(participants))
                    .order_by(SurveyAnswer.id)
                ),
                "refusals": (
                    select(Refusal.__table__)
                    .where(Refusal.experiment_id == eid)
                    .order_by(Refusal.id)
                ),
            }
            result = {"experiments": [dict(experiment)]}
            for name, statement in statements.items():
                if statement is not None and not (for_analysis and name in ANALYSIS_SKIPS):
                    result[name] = rows(statement)
            if not for_analysis:
                return Tables(result)
            logs = load_logs(db, runs)
    finally:
        if isinstance(source, str):
            engine.dispose()
    return Tables(result, logs, run_rows_from(source))


def columns_of(name: str) -> list[str]:
    names = [c.name for c in table(name).columns]
    if name == "participants":
        names += list(DERIVED_PARTICIPANT_COLUMNS)
    return names


FORMULA_STARTS = ("=", "+", "-", "@", "\t", "\r")
"""A spreadsheet reads a cell starting with one of these as a formula (OWASP, "CSV
Injection")."""


def escape_cell(text: str) -> str:
    """A text cell a spreadsheet shows as text: one starting like a formula, or with the
    escape itself, gets a leading ``'`` (reversed by ``unescape_cell``)."""
    return "'" + text if text.startswith((*FORMULA_STARTS, "'")) else text


def unescape_cell(text: str) -> str:
    return text[1:] if text.startswith("'") else text


def to_text(value: Any) -> str:
    """A value as its CSV cell (``docs/export.md``); text is escaped against formulas."""
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, dict | list):
        return json.dumps(value, separators=(",", ":"))
    if isinstance(value, datetime):
        return value.isoformat()
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, str):
        return escape_cell(value)
    return str(value)


def from_text(name: str, column: str, text: str) -> Any:
    if column in DERIVED_PARTICIPANT_COLUMNS:
        return int(text) if text else 0
    kind = table(name).columns[column].type
    if text == "" and not isinstance(kind, JSON):
        return None
    if isinstance(kind, Boolean):
        return text == "true"
    if isinstance(kind, Integer):
        return int(text)
    if isinstance(kind, Double):
        return float(text)
    if isinstance(kind, JSON):
        return json.loads(text) if text else None
    if isinstance(kind, DateTime):
        return datetime.fromisoformat(text)
    return unescape_cell(text)


def write_export(tables: Tables, folder: Path) -> list[Path]:
    folder.mkdir(parents=True, exist_ok=True)
    written = []
    for name in TABLES:
        path = folder / f"{name}.csv"
        columns = columns_of(name)
        with path.open("w", newline="", encoding="utf-8") as handle:
            writer = csv.writer(handle)
            writer.writerow(columns)
            for row in tables[name]:
                writer.writerow([to_text(row.get(c)) for c in columns])
        written.append(path)
    return written


EXPORTED_BEFORE = {"presses": "feedback"}
"""Tables an older export wrote under another name (schema revision 0007 renamed them)."""
COLUMNS_EXPORTED_BEFORE = {"credits": {"feedback_seq": "press_seq"}}


def load_from_export(folder: Path) -> Tables:
    """An export folder (``write_export``), also one written before revision 0007."""
    if not (folder / "experiments.csv").exists():
        raise DataError(f"{folder} is not an export folder (no experiments.csv)")
    result: dict[str, list[Row]] = {}
    for name in TABLES:
        path = folder / f"{name}.csv"
        if not path.exists() and name in EXPORTED_BEFORE:
            path = folder / f"{EXPORTED_BEFORE[name]}.csv"
        if not path.exists():
            raise DataError(f"export is missing {name}.csv")
        renamed = COLUMNS_EXPORTED_BEFORE.get(name, {})
        with path.open(newline="", encoding="utf-8") as handle:
            reader = csv.DictReader(handle)
            reader.fieldnames = [renamed.get(k, k) for k in reader.fieldnames or ()]
            result[name] = [{k: from_text(name, k, v) for k, v in row.items()} for row in reader]
    if len(result["experiments"]) != 1:
        raise DataError("an export holds exactly one experiment")
    return Tables(result)
