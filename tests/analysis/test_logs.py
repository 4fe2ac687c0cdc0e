"""The per-run log summaries: from the database's aggregates, equal to those from the rows."""

from __future__ import annotations

import numpy as np
import pytest

from analysis.data import load_from_db
from analysis.logs import RunLog, RunLogs, histogram_median
from kermitbot.simulation.study import simulate_experiment
from kermitbot.study.database import Database, upgrade_schema


def test_histogram_median_is_numpys_median() -> None:
    rng = np.random.default_rng(2)
    for size in (1, 2, 7, 40, 41):
        sample = rng.integers(0, 6, size).astype(float)
        values, counts = np.unique(sample, return_counts=True)
        assert histogram_median(values, counts) == np.median(sample)


def test_a_run_log_from_its_columns() -> None:
    log = RunLog.of(
        [False, True, False, False, True], [False, False, True, False, False],
        [10, 10, 30, 20, 20], [(1.0, 0), (-1.0, 2), (1.0, 4), (0.0, 4)],
    )  # fmt: skip
    assert log.steps == 5 and log.goal_steps.tolist() == [1, 4] and log.pit_steps.tolist() == [2]
    assert log.td_updates_median == 20.0
    assert log.presses == 4  # a zero-valued press counts as a press, neither sign
    assert log.positive_steps.tolist() == [0, 4] and log.negative_steps.tolist() == [2]


def test_database_aggregates_equal_the_logs_rows(database_url: str) -> None:
    """aVI-TAMER runs (TD updates vary by step) and a pit, on SQLite and PostgreSQL."""
    upgrade_schema(database_url)
    db = Database(database_url)
    slug, _ = simulate_experiment(db, "failure-state", 1, "crowd", 3, progress=False)
    db.dispose()
    rows = load_from_db(database_url, slug)
    summarised = load_from_db(database_url, slug, for_analysis=True)
    assert "steps" not in summarised.rows and "credits" not in summarised.rows
    expected = RunLogs.from_rows(rows["steps"], rows["presses"])
    runs = [r["id"] for r in rows["runs"]]
    assert runs
    for run in runs:
        got, want = summarised.run_logs().run(run), expected.run(run)
        assert got.steps == want.steps > 0
        assert got.td_updates_median == pytest.approx(want.td_updates_median)
        assert got.presses == want.presses
        for name in ("goal_steps", "pit_steps", "positive_steps", "negative_steps"):
            assert getattr(got, name).tolist() == getattr(want, name).tolist()
    assert any(expected.run(r).pit_steps.size for r in runs)  # the pit was exercised
    varied = [len({s["td_updates"] for s in rows["steps"] if s["run_id"] == r}) > 1 for r in runs]
    assert any(varied)  # and runs whose median comes from the histogram
    steps, presses = summarised.run_rows(runs[0])
    assert [s["index"] for s in steps] == list(range(len(steps)))
    assert presses == [f for f in rows["presses"] if f["run_id"] == runs[0]]
