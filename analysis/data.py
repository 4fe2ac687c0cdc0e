"""An experiment's rows, from the database or from an ``analysis export`` folder.

Both sources give the same ``Tables``: for each table, a list of row dicts with Python
values, so everything downstream is the same whichever the data came from. The export is
one CSV file per table (``docs/export.md``): a header of column names, empty cells for
NULL, JSON columns as JSON text, booleans as ``true``/``false``, times as ISO 8601.
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from typing import Any

from sqlalchemy import (
    JSON,
    Boolean,
    DateTime,
    Double,
    Engine,
    Integer,
    Table,
    create_engine,
    func,
    select,
)

from app.db.models import (
    Assignment,
    Base,
    Condition,
    Credit,
    Experiment,
    Feedback,
    Participant,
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
    "feedback",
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
    rows: dict[str, list[Row]]

    def __getitem__(self, name: str) -> list[Row]:
        return self.rows[name]

    @property
    def experiment(self) -> Row:
        return self.rows["experiments"][0]


def table(name: str) -> Table:
    found = Base.metadata.tables[name]
    return found


def load_from_db(source: str | Engine, slug: str) -> Tables:
    """One experiment's rows, from a database URL (connected for this load) or an engine of
    the caller's (the server's own)."""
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
            result = {
                "experiments": [dict(experiment)],
                "conditions": rows(
                    select(Condition.__table__)
                    .where(Condition.experiment_id == eid)
                    .order_by(Condition.id)
                ),
                "participants": rows(
                    select(Participant.__table__, earlier.label("earlier_participations"))
                    .where(Participant.experiment_id == eid)
                    .order_by(Participant.id)
                ),
                "assignments": rows(
                    select(Assignment.__table__)
                    .where(Assignment.experiment_id == eid)
                    .order_by(Assignment.id)
                ),
                "runs": rows(select(Run.__table__).where(Run.id.in_(runs)).order_by(Run.id)),
                "steps": rows(
                    select(Step.__table__)
                    .where(Step.run_id.in_(runs))
                    .order_by(Step.run_id, Step.index)
                ),
                "feedback": rows(
                    select(Feedback.__table__)
                    .where(Feedback.run_id.in_(runs))
                    .order_by(Feedback.run_id, Feedback.seq)
                ),
                "credits": rows(
                    select(Credit.__table__).where(Credit.run_id.in_(runs)).order_by(Credit.id)
                ),
                "session_events": rows(
                    select(SessionEvent.__table__)
                    .where(SessionEvent.participant_id.in_(participants))
                    .order_by(SessionEvent.id)
                ),
                "survey_answers": rows(
                    select(SurveyAnswer.__table__)
                    .where(SurveyAnswer.participant_id.in_(participants))
                    .order_by(SurveyAnswer.id)
                ),
                "refusals": rows(
                    select(Refusal.__table__)
                    .where(Refusal.experiment_id == eid)
                    .order_by(Refusal.id)
                ),
            }
    finally:
        if isinstance(source, str):
            engine.dispose()
    return Tables(result)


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


def load_from_export(folder: Path) -> Tables:
    if not (folder / "experiments.csv").exists():
        raise DataError(f"{folder} is not an export folder (no experiments.csv)")
    result: dict[str, list[Row]] = {}
    for name in TABLES:
        path = folder / f"{name}.csv"
        if not path.exists():
            raise DataError(f"export is missing {path.name}")
        with path.open(newline="", encoding="utf-8") as handle:
            reader = csv.DictReader(handle)
            result[name] = [{k: from_text(name, k, v) for k, v in row.items()} for row in reader]
    if len(result["experiments"]) != 1:
        raise DataError("an export holds exactly one experiment")
    return Tables(result)
