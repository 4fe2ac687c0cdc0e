"""The analysis of a target behaviour: each run's final agreement, measured by replaying its
log, equals the agreement of the agent its server stored at the run's end (its final
snapshot), and the report shows it per condition with a figure."""

from __future__ import annotations

from functools import partial
from importlib import resources
from pathlib import Path

import orjson
import pytest

from agent.behaviours import agreement, parse_behaviour
from agent.gridworld import Cell, load_map
from agent.learner import Learner
from analysis.analyze import analyze
from analysis.data import load_from_db
from analysis.report import write_report
from kermitbot.simulation.study import simulate_experiment
from kermitbot.study.database import Database, upgrade_schema


def down_the_left_side() -> str:
    lines = resources.files("agent").joinpath("maps", "loop_maze.txt").read_text().splitlines()
    for x, y, arrow in [(0, y, "v") for y in range(5)] + [(x, 5, ">") for x in range(5)]:
        row = lines[2 * y + 1]
        lines[2 * y + 1] = row[: 4 * x + 2] + arrow + row[4 * x + 3 :]
    return "\n".join(lines) + "\n"


def greedy_of(agent: Learner, cell: Cell) -> list[int]:
    return agent.greedy_actions(agent.task.state_of(cell))


def test_the_final_agreement_is_the_stored_agents(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'behaviour.db'}"
    upgrade_schema(url)
    db = Database(url)
    behaviour = parse_behaviour(
        down_the_left_side(), load_map("loop_maze"), "down-left", "Go down the left side."
    )
    simulate_experiment(
        db, "local-bias", 2, "crowd", seed=4, slug="b", progress=False, workers=1,
        behaviour=behaviour,
    )  # fmt: skip
    tables = load_from_db(db.engine, "b", for_analysis=True)
    result = analyze(tables, include_simulated=True, heat_maps=False, workers=1)
    runs = {r["id"]: r for r in tables["runs"]}
    analysed = result.analysed()
    assert analysed
    for m in analysed:
        assert m.run_id is not None
        stored = runs[m.run_id]["final_snapshot_text"]
        agent = Learner.restore(orjson.loads(stored))
        expected = agreement(behaviour, partial(greedy_of, agent))
        assert m.extra["final_agreement"] == pytest.approx(expected, abs=1e-12)
    order = ["VI-cont", "aVI-cont", "aVI-epis"]
    with_runs = [c for c in order if any(m.condition == c for m in analysed)]
    assert [c.condition for c in result.behaviour] == with_runs
    out = tmp_path / "report"
    write_report(result, out)
    text = (out / "report.md").read_text()
    assert "## Target behaviour" in text and "Taught: down-left: Go down the left side." in text
    assert "**This experiment teaches a target behaviour**" in text
    assert (out / "figures" / "behaviour_agreement.png").exists()
    db.dispose()
