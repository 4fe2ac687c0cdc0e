"""``analysis export --format minari``: a study's runs as Minari datasets, read back with
Minari itself; every stored press, its time and the credit it gave are recovered, and the
moves are the stored steps."""

from __future__ import annotations

import math
import os
from pathlib import Path

import minari
import pytest
from sqlalchemy import select

from agent.gridworld import ACTIONS, TaskSpec, make_task
from kermitbot.cli.analysis import main as analysis_main
from kermitbot.environments import STEP_COST
from kermitbot.simulation.study import simulate_experiment
from kermitbot.study.database import Database, upgrade_schema
from kermitbot.study.models import Condition, Credit, Press, Run, Step


@pytest.fixture(scope="module")
def study(tmp_path_factory: pytest.TempPathFactory) -> tuple[str, Path]:
    folder = tmp_path_factory.mktemp("minari")
    url = f"sqlite:///{folder / 'study.db'}"
    upgrade_schema(url)
    database = Database(url)
    simulate_experiment(database, "failure-state", 2, "crowd", seed=5, slug="sim", progress=False)
    database.dispose()
    out = folder / "datasets"
    code = analysis_main(
        [
            "export",
            "--db",
            url,
            "--experiment",
            "sim",
            "--out",
            str(out),
            "--format",
            "minari",
            "--include-simulated",
        ]
    )
    assert code == 0
    return url, out


def load(out: Path, dataset_id: str) -> minari.MinariDataset:
    os.environ["MINARI_DATASETS_PATH"] = str(out)
    try:
        return minari.load_dataset(dataset_id)
    finally:
        del os.environ["MINARI_DATASETS_PATH"]


def test_every_stored_press_and_credit_is_in_the_datasets(study: tuple[str, Path]) -> None:
    url, out = study
    db = Database(url)
    with db.session() as session:
        conditions = {c.id: c.name for c in session.scalars(select(Condition))}
        runs = session.scalars(select(Run).where(Run.phase == "training")).all()
        stored_presses = {
            (p.run_id, p.seq): (p.participant_time, p.value, p.step_on_screen)
            for p in session.scalars(select(Press))
            if p.run_id in {r.id for r in runs}
        }
        stored_credits = {
            (c.run_id, c.press_seq, c.step_index): c.share
            for c in session.scalars(select(Credit))
            if c.run_id in {r.id for r in runs}
        }
        stored_steps = {
            (s.run_id, s.index): s
            for s in session.scalars(select(Step))
            if s.run_id in {r.id for r in runs}
        }
        found_presses: dict[tuple[int, int], tuple[float, float, int]] = {}
        found_credits: dict[tuple[int, int, int], float] = {}
        found_steps: set[tuple[int, int]] = set()
        for condition_id, name in conditions.items():
            dataset = load(out, f"kermitbot/sim/{name}-training-v0")
            task = make_task(TaskSpec(pit=True))
            assert dataset.total_steps == sum(
                r.steps for r in runs if r.condition_id == condition_id
            )
            for episode in dataset.iterate_episodes():
                infos = episode.infos
                assert infos["step"][0] == -1  # the reset's info holds no step
                for t in range(len(episode.actions)):
                    run_id, index = int(infos["run"][t + 1]), int(infos["step"][t + 1])
                    step = stored_steps[(run_id, index)]
                    found_steps.add((run_id, index))
                    assert task.cells[int(episode.observations[t])] == (step.x, step.y)
                    assert ACTIONS[int(episode.actions[t])] == ACTIONS[step.action]
                    assert task.cells[int(episode.observations[t + 1])] == (
                        step.next_x,
                        step.next_y,
                    )
                    assert episode.rewards[t] == STEP_COST
                    assert bool(episode.terminations[t]) == (step.goal or step.pit)
                    for seq, time, value in zip(
                        infos["press_seq"][t + 1],
                        infos["press_time"][t + 1],
                        infos["press_value"][t + 1],
                        strict=True,
                    ):
                        if seq == -1:
                            assert math.isnan(time)
                            continue
                        assert (run_id, int(seq)) not in found_presses  # once only
                        found_presses[(run_id, int(seq))] = (float(time), float(value), index)
                    label = 0.0
                    for seq, share in zip(
                        infos["credit_seq"][t + 1], infos["credit_share"][t + 1], strict=True
                    ):
                        if seq != -1:
                            found_credits[(run_id, int(seq), index)] = float(share)
                            label += float(share) * stored_presses[(run_id, int(seq))][1]
                    assert infos["human_reward"][t + 1] == pytest.approx(label, abs=1e-12)
    db.dispose()
    assert stored_presses and found_presses == stored_presses
    assert stored_credits and found_credits == stored_credits
    assert found_steps == stored_steps.keys()


def test_the_metadata_names_the_study_and_the_condition(study: tuple[str, Path]) -> None:
    url, out = study
    db = Database(url)
    with db.session() as session:
        name = session.scalars(select(Condition.name)).first()
    db.dispose()
    assert name is not None
    dataset = load(out, f"kermitbot/sim/{name}-training-v0")
    metadata = dataset.storage.metadata
    assert metadata["kermitbot_condition"] == name
    assert '"slug": "sim"' in metadata["kermitbot_experiment"]
    assert '"pit": true' in metadata["kermitbot_run_spec"]
    env = dataset.recover_environment()
    assert env.unwrapped.task.pit is not None  # the condition's own task


def test_simulated_runs_are_left_out_unless_asked_for(
    study: tuple[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    url, _ = study
    args = ["export", "--db", url, "--experiment", "sim", "--out", str(tmp_path), "--format"]
    assert analysis_main([*args, "minari"]) == 2
    assert "no training runs to export" in capsys.readouterr().err
