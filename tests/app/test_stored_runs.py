"""Runs stored by an earlier schema replay exactly as they ran.

``tests/fixtures/avi_runs_schema_0003.sql.gz`` is a SQLite dump made by the code of schema
revision 0003 (simulated ``local-bias`` sessions: two aVI-TAMER runs whose budget was
``avi_updates_per_step``, and one VI-TAMER run). Its stored steps and final snapshots are what
that code did live; replaying them with today's code must give the same actions and TD-update
counts, and the same final models to rounding.
"""

from __future__ import annotations

import gzip
import sqlite3
from pathlib import Path
from typing import Any

import pytest
from sqlalchemy import select

from agent.engine import StepTaken
from kermitbot.study.database import Database, upgrade_schema
from kermitbot.study.models import Run, Step

from .log_checks import replay_stored

FIXTURE = Path(__file__).resolve().parent.parent / "fixtures" / "avi_runs_schema_0003.sql.gz"


def restore_dump(path: Path) -> str:
    connection = sqlite3.connect(path)
    with gzip.open(FIXTURE, "rt") as dump:
        connection.executescript(dump.read())
    connection.close()
    return f"sqlite:///{path}"


def numbers(value: Any) -> list[Any]:
    """A snapshot's numbers in a fixed order (keys sorted), its strings kept as they are."""
    if isinstance(value, dict):
        return [item for key in sorted(value) for item in [key, *numbers(value[key])]]
    if isinstance(value, list | tuple):
        return [item for v in value for item in numbers(v)]
    return [value]


def test_runs_stored_with_an_update_budget_replay_as_they_ran(tmp_path: Path) -> None:
    url = restore_dump(tmp_path / "stored.db")
    upgrade_schema(url)
    db = Database(url)
    algorithms = []
    with db.session() as session:
        for run in session.scalars(select(Run).order_by(Run.id)).all():
            algorithms.append(run.run_spec["learner"]["algorithm"])
            steps = session.scalars(
                select(Step).where(Step.run_id == run.id).order_by(Step.index)
            ).all()
            engine, outputs = replay_stored(session, run)
            replayed = [o for o in outputs if isinstance(o, StepTaken)]
            assert [s.action for s in replayed] == [s.action for s in steps]
            assert [s.td_updates for s in replayed] == [s.td_updates for s in steps]
            assert run.final_snapshot is not None
            snapshot = engine.learner.snapshot()
            # The fixture was made on another machine: BLAS and SIMD kernels differ between
            # CPUs in the last bits of a sum, so the models agree to rounding (the actions
            # above, which the models decide, are identical).
            assert numbers(snapshot["weights"]) == pytest.approx(
                numbers(run.final_snapshot["weights"]), rel=0, abs=1e-12
            )
            stored, replayed_planner = run.final_snapshot["planner"], snapshot["planner"]
            assert numbers({key: replayed_planner[key] for key in stored}) == pytest.approx(
                numbers(stored), rel=0, abs=1e-12
            )
            # what the planner's snapshot says today and did not then: how it ran
            added = {k: v for k, v in replayed_planner.items() if k not in stored}
            assert added in (
                {"at_gamma_one": "least-tried"},
                {"sweep_interval_s": None, "order": "rows"},
            )
    db.dispose()
    assert algorithms.count("avi") == 2
