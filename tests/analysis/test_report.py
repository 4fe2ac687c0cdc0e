"""The whole report on simulated experiments of every preset, from the database and an export."""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

import pytest

from analysis.data import load_from_db, load_from_export
from kermitbot.cli.analysis import main as analysis_main
from kermitbot.simulation.study import simulate_experiment
from kermitbot.study.database import Database, upgrade_schema


def simulated(url: str, preset: str, per_condition: int = 3, seed: int = 5) -> str:
    upgrade_schema(url)
    db = Database(url)
    slug, _ = simulate_experiment(db, preset, per_condition, "crowd", seed, progress=False)
    db.dispose()
    return slug


@pytest.mark.slow
@pytest.mark.parametrize(
    "preset", ["episodic-discount", "continuing-task", "local-bias", "failure-state"]
)
def test_report_of_each_preset(preset: str, sqlite_url: str, tmp_path: Path) -> None:
    slug = simulated(sqlite_url, preset)
    out = tmp_path / "report"
    args = [
        "report",
        "--db",
        sqlite_url,
        "--experiment",
        slug,
        "--out",
        str(out),
        "--include-simulated",
        "--quiet",
    ]
    assert analysis_main(args) == 0
    for name in ("report.html", "report.md", "results.json", "participants.csv"):
        assert (out / name).stat().st_size > 0
    results = json.loads((out / "results.json").read_text())
    conditions = results["conditions"]
    assert all(c["enrolled"] == 3 for c in conditions.values())
    with (out / "participants.csv").open() as handle:
        rows = list(csv.DictReader(handle))
    assert len(rows) == 3 * len(conditions)
    for row in rows:  # the aVI budget, in the unit of the study's medians (589 / 1,004)
        expected = "1000" if row["algorithm"] == "avi" else ""
        assert row["planning_trajectories_per_step"] == expected
    for name, c in conditions.items():
        analysed = [r for r in rows if r["condition"] == name and not r["excluded"]]
        assert c["analysed"] == len(analysed)
        assert c["success"]["full"] == sum(r["success"] == "full" for r in analysed)
    names = {t["name"] for t in results["tests"]}
    assert any(n.startswith("Fisher Success") for n in names)
    assert {"MWU Episodes Finished", "MWU Time To Goal", "Fisher Relapse"} <= names
    assert all(t["p_value"] is not None or t["note"] for t in results["tests"])
    assert all(t["method"] for t in results["tests"])
    if preset in ("episodic-discount", "continuing-task"):
        assert any(n.startswith("Spearman discount factor vs ratio") for n in names)
    figures = {p.name for p in (out / "figures").iterdir()}
    assert {
        "success_by_condition.png",
        "success_by_condition.svg",
        "ratio_by_condition.png",
        "pvalues.svg",
    } <= figures
    html = (out / "report.html").read_text()
    assert "data:image/png;base64," in html and "<table>" in html and 'src="figures' not in html
    check_analyst_outputs(out, results)


EFFECTS_OF = {
    "Fisher": {"rate_difference", "odds_ratio"},
    "MWU": {"probability_of_superiority", "rank_biserial"},
    "Spearman": {"rho"},
}


def check_analyst_outputs(out: Path, results: dict[str, Any]) -> None:
    """Effects with intervals, Holm's p, the Figure 13 table, tidy tests, the curves, the
    post-training order and the rendered conventions."""
    for t in results["tests"]:
        if t["p_value"] is None:
            continue
        kind = t["name"].split()[0]
        assert set(t["effects"]) == EFFECTS_OF[kind], t["name"]
        for e in t["effects"].values():
            if e["low"] is not None and e["high"] is not None:  # JSON writes ∞ as "inf"
                assert float(e["low"]) <= float(e["high"])
        assert t["p_holm"] is not None and t["p_holm"] >= t["p_value"] - 1e-15
    with (out / "tests.csv").open() as handle:
        tidy = list(csv.DictReader(handle))
    assert len(tidy) == len(results["tests"]) + len(results["additional_tests"])
    assert [r["name"] for r in tidy[: len(results["tests"])]] == [
        t["name"] for t in results["tests"]
    ]
    markdown = (out / "report.md").read_text()
    pairwise = [t for t in results["tests"] if len(t["groups"]) == 2]
    for t in pairwise:  # every pair × every pairwise test has a cell
        row = next(
            line
            for line in markdown.splitlines()
            if line.startswith(f"| {' vs '.join(t['groups'])} |")
        )
        assert row.count("|") == len({p["name"] for p in pairwise}) + 2
    assert [c["condition"] for c in results["survival"]] == [
        c for c in results["conditions"] if results["conditions"][c]["analysed"]
    ]
    order = list(results["conditions"])
    post = list(results["post_training"])
    assert post == sorted(post, key=order.index)
    figures = {p.name for p in (out / "figures").iterdir()}
    assert {"learning_curves.png", "time_to_first_goal.png"} <= figures
    html = (out / "report.html").read_text()
    conventions = html[html.index("<h2>Conventions</h2>") :]
    assert "<strong>Window</strong>" in conventions and "**" not in conventions
    assert "<code>agent.presets</code>" in conventions and "``" not in conventions


def test_simulated_participants_are_excluded_by_default(sqlite_url: str, tmp_path: Path) -> None:
    slug = simulated(sqlite_url, "local-bias", per_condition=2)
    out = tmp_path / "r"
    assert (
        analysis_main(
            [
                "report",
                "--db",
                sqlite_url,
                "--experiment",
                slug,
                "--out",
                str(out),
                "--quiet",
                "--no-heat-maps",
            ]
        )
        == 0
    )
    results = json.loads((out / "results.json").read_text())
    assert all(
        c["analysed"] == 0 and c["excluded"] == {"simulated": 2}
        for c in results["conditions"].values()
    )
    assert all(t["note"] for t in results["tests"])  # nothing to test: each says why


def test_report_from_an_export_equals_the_report_from_the_database(
    database_url: str, tmp_path: Path
) -> None:
    slug = simulated(database_url, "continuing-task", per_condition=2, seed=8)
    export = tmp_path / "export"
    assert (
        analysis_main(["export", "--db", database_url, "--experiment", slug, "--out", str(export)])
        == 0
    )
    assert {p.name for p in export.iterdir()} >= {
        "steps.csv",
        "presses.csv",
        "credits.csv",
        "runs.csv",
    }
    common = ["--out", "--include-simulated", "--quiet"]
    from_db, from_export = tmp_path / "db", tmp_path / "csv"
    assert (
        analysis_main(
            [
                "report",
                "--db",
                database_url,
                "--experiment",
                slug,
                common[0],
                str(from_db),
                *common[1:],
            ]
        )
        == 0
    )
    assert (
        analysis_main(["report", "--export", str(export), common[0], str(from_export), *common[1:]])
        == 0
    )
    assert (from_db / "results.json").read_text() == (from_export / "results.json").read_text()
    assert (from_db / "participants.csv").read_text() == (
        from_export / "participants.csv"
    ).read_text()
    # an export written before schema revision 0007 (feedback.csv, credits.feedback_seq)
    (export / "presses.csv").rename(export / "feedback.csv")
    credits = (export / "credits.csv").read_text()
    assert credits.startswith("id,run_id,press_seq,")
    (export / "credits.csv").write_text(credits.replace("press_seq", "feedback_seq", 1))
    assert load_from_export(export).rows == load_from_db(database_url, slug).rows


def test_unknown_experiment_and_bad_export_are_clear_errors(
    sqlite_url: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    upgrade_schema(sqlite_url)
    assert (
        analysis_main(
            ["report", "--db", sqlite_url, "--experiment", "nope", "--out", str(tmp_path)]
        )
        == 2
    )
    assert "analysis report: no experiment 'nope'" in capsys.readouterr().err
    assert analysis_main(["report", "--export", str(tmp_path), "--out", str(tmp_path / "o")]) == 2
    assert "not an export folder" in capsys.readouterr().err


def test_parquet_export_holds_the_same_rows_as_the_database(
    sqlite_url: str, tmp_path: Path
) -> None:
    import pyarrow.parquet as pq

    from analysis.data import TABLES, load_from_db

    slug = simulated(sqlite_url, "episodic-discount", per_condition=1, seed=2)
    out = tmp_path / "parquet"
    args = ["export", "--db", sqlite_url, "--experiment", slug, "--out", str(out)]
    assert analysis_main([*args, "--format", "parquet"]) == 0
    tables = load_from_db(sqlite_url, slug)
    for name in TABLES:
        read = pq.read_table(out / f"{name}.parquet").to_pylist()
        assert len(read) == len(tables[name]), name
    steps = pq.read_table(out / "steps.parquet")
    assert steps.schema.field("goal").type == "bool"
    assert steps.column("index").to_pylist() == [s["index"] for s in tables["steps"]]
    runs = pq.read_table(out / "runs.parquet").to_pylist()
    assert [json.loads(r["run_spec"]) for r in runs] == [r["run_spec"] for r in tables["runs"]]
    assert [r["started_at"].replace(tzinfo=None) for r in runs] == [
        r["started_at"].replace(tzinfo=None) for r in tables["runs"]
    ]


def test_compare_command_writes_the_cross_experiment_tests(
    sqlite_url: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    episodic = simulated(sqlite_url, "episodic-discount", per_condition=2, seed=4)
    continuing = simulated(sqlite_url, "continuing-task", per_condition=2, seed=4)
    out = tmp_path / "compare"
    args = ["compare", "--db", sqlite_url, "--experiments", continuing, episodic]
    assert analysis_main([*args, "--out", str(out), "--include-simulated"]) == 0
    [found] = json.loads((out / "compare.json").read_text())
    assert found["groups"] == [f"{episodic}:gamma-0", f"{continuing}:gamma-0"]
    assert found["paper"]["p"] == 0.2890 and found["name"] == "Fisher Success (5)"
    assert all(n <= 2 for n in found["n"])  # the γ = 0 trainers kept after exclusions
    with (out / "tests.csv").open() as handle:
        assert [r["name"] for r in csv.DictReader(handle)] == ["Fisher Success (5)"]
    assert "0.2890" in (out / "compare.md").read_text()
    assert analysis_main(["compare", "--db", sqlite_url, "--out", str(out)]) == 2
    assert "--experiments" in capsys.readouterr().err
