"""Tidy tables for R and pandas: one row per test (``tests.csv``), and the export's tables as
Parquet (``analysis export --format parquet``)."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Any

from analysis.data import TABLES, Tables, columns_of, table
from analysis.stats import TestResult

EFFECTS = (
    "rate_difference",
    "odds_ratio",
    "probability_of_superiority",
    "rank_biserial",
    "rho",
)
"""Every effect a test can report (``analysis.effects``): a column group each."""
TEST_COLUMNS = (
    "name", "family", "group_a", "group_b", "groups", "n_a", "n_b", "statistic_name",
    "statistic", "p_value", "p_holm", "better", "method", "note",
    *(f"{e}_{part}" for e in EFFECTS for part in ("value", "low", "high", "method")),
    "details",
)  # fmt: skip


def _number(value: float | None) -> float | None:
    """NaN as an empty cell; ±∞ stays (written "inf", which R and pandas read)."""
    return None if value is None or math.isnan(value) else value


def test_row(t: TestResult) -> dict[str, Any]:
    """A test as one flat row: the first two groups and sizes in columns of their own (a
    test of one condition has no group_b), every group in ``groups`` (``;``-separated)."""
    row: dict[str, Any] = {
        "name": t.name,
        "family": t.family,
        "group_a": t.groups[0] if t.groups else None,
        "group_b": t.groups[1] if len(t.groups) == 2 else None,
        "groups": ";".join(t.groups),
        "n_a": t.n[0] if t.n else None,
        "n_b": t.n[1] if len(t.n) > 1 else None,
        "statistic_name": t.statistic_name or None,
        "statistic": _number(t.statistic),
        "p_value": t.p_value,
        "p_holm": t.p_holm,
        "better": t.better,
        "method": t.method,
        "note": t.note,
        "details": json.dumps(t.details, default=str, separators=(",", ":")),
    }
    for name in EFFECTS:
        e = t.effects.get(name)
        row[f"{name}_value"] = _number(e.value) if e else None
        row[f"{name}_low"] = _number(e.low) if e else None
        row[f"{name}_high"] = _number(e.high) if e else None
        row[f"{name}_method"] = e.method if e else None
    return row


def write_tests_csv(tests: list[TestResult], path: Path) -> None:
    with path.open("w", newline="", encoding="utf-8") as handle:
        writer = csv.DictWriter(handle, TEST_COLUMNS)
        writer.writeheader()
        for t in tests:
            writer.writerow({k: "" if v is None else v for k, v in test_row(t).items()})


def json_text(value: Any) -> str:
    return json.dumps(value, separators=(",", ":"))


def is_json(name: str, column: str) -> bool:
    from sqlalchemy import JSON

    return column in table(name).columns and isinstance(table(name).columns[column].type, JSON)


def arrow_type(name: str, column: str) -> Any:
    import pyarrow as pa
    from sqlalchemy import Boolean, DateTime, Double, Integer

    if column not in table(name).columns:
        return pa.int64()  # a derived count (``DERIVED_PARTICIPANT_COLUMNS``)
    kind = table(name).columns[column].type
    if isinstance(kind, Boolean):
        return pa.bool_()
    if isinstance(kind, Integer):
        return pa.int64()
    if isinstance(kind, Double):
        return pa.float64()
    if isinstance(kind, DateTime):
        return pa.timestamp("us", tz="UTC")
    return pa.string()


def write_parquet(tables: Tables, folder: Path) -> list[Path]:
    """One Parquet file per table, the same columns as the CSV export; JSON columns as JSON
    text, times in UTC."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    folder.mkdir(parents=True, exist_ok=True)
    written = []
    for name in TABLES:
        columns = columns_of(name)
        types = {c: arrow_type(name, c) for c in columns}
        arrays = []
        for c in columns:
            values = [row.get(c) for row in tables[name]]
            if is_json(name, c):
                values = [None if v is None else json_text(v) for v in values]
            arrays.append(pa.array(values, type=types[c]))
        path = folder / f"{name}.parquet"
        pq.write_table(pa.table(arrays, names=columns), path)
        written.append(path)
    return written
