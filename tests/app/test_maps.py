"""Experimenters' own maps: the admin's editor and preview, the CLI, and an experiment whose
every condition, driving practice and replay use the map."""

from __future__ import annotations

from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import select

from agent.gridworld import TaskSpec
from app.live.runs import control_task
from kermitbot.cli.main import main
from kermitbot.study.models import Experiment, Run

from .factories import enter, log_in, services, to_control
from .ws_driver import Trainer

CORRIDOR = """\
+---+---+---+---+
| S   .   .   G |
+   +---+---+   +
| .   .   F   . |
+---+---+---+---+
"""
# (2, 0) and (2, 1) are walled off from the water
WALLED = "+---+---+---+\n| S   G | . |\n+   +   +   +\n| .   . | . |\n+---+---+---+\n"


def experiment(client: TestClient, slug: str) -> Experiment:
    with services(client).db.session() as db:
        found = db.scalar(select(Experiment).where(Experiment.slug == slug))
        assert found is not None
        found.conditions  # noqa: B018 (loaded before the session closes)
        db.expunge(found)
        return found


def test_the_preview_shows_the_map_or_every_problem_and_where(client: TestClient) -> None:
    csrf = log_in(client)
    headers = {"x-csrf-token": csrf}
    good = client.post(
        "/admin/api/maps/check",
        data={"map_name": "corridor", "map_text": CORRIDOR},
        headers=headers,
    ).json()
    assert good["ok"] and (good["map"]["width"], good["map"]["height"]) == (4, 2)
    assert good["map"]["start"] == [0, 0] and good["map"]["pit"] == [2, 1]
    assert good["summary"][1].startswith("shortest path 3 moves")
    bad = client.post(
        "/admin/api/maps/check", data={"map_name": "walled", "map_text": WALLED}, headers=headers
    ).json()
    assert bad == {
        "ok": False,
        "problems": [
            "line 2, column 11: the water cannot be reached from 2 open cells: (2, 0), (2, 1) "
            "(open a wall, or mark them # )"
        ],
    }
    named = client.post(
        "/admin/api/maps/check",
        data={"map_name": "Bad Name!", "map_text": CORRIDOR},
        headers=headers,
    ).json()
    assert not named["ok"] and "name" in named["problems"][0]


def test_an_experiment_on_the_experimenters_map(client: TestClient) -> None:
    csrf = log_in(client)
    form = {"csrf": csrf, "preset": "local-bias", "slug": "mine", "map_name": "corridor"}
    refused = client.post("/admin/experiments", data={**form, "map_text": WALLED})
    assert refused.status_code == 400 and "cannot be reached from 2 open cells" in refused.text
    assert client.post("/admin/experiments", data={**form, "map_text": CORRIDOR}).status_code == 200
    created = experiment(client, "mine")
    tasks = {TaskSpec.from_dict(c.run_spec["task"]) for c in created.conditions}
    assert {(t.map_name, t.map_text) for t in tasks} == {("corridor", CORRIDOR)}
    assert {t.episodic for t in tasks} == {False, True}  # the preset's variants are kept
    assert control_task(created) == TaskSpec(map_name="corridor", map_text=CORRIDOR)
    # a participant drives and trains on it, and the runs replay from what they stored
    token = enter(client, "mine")
    to_control(client, token)
    with client.websocket_connect(f"/ws/{token}") as ws:
        trainer = Trainer(ws)
        hello = trainer.until("hello")
        assert hello["map"]["name"] == "corridor" and hello["map"]["width"] == 4
    with services(client).db.session() as db:
        control = db.scalar(select(Run).where(Run.phase == "control"))
        assert control is not None and control.run_spec["task"]["map_text"] == CORRIDOR


def test_a_preset_with_the_pit_needs_a_map_with_one(client: TestClient) -> None:
    csrf = log_in(client)
    no_pit = CORRIDOR.replace("F", ".")
    form = {"csrf": csrf, "preset": "failure-state", "slug": "nopit", "map_text": no_pit}
    refused = client.post("/admin/experiments", data=form)
    assert refused.status_code == 400 and "has no pit" in refused.text


def test_the_cli_checks_a_map_and_creates_an_experiment_on_it(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    good, bad = tmp_path / "corridor.txt", tmp_path / "walled.txt"
    good.write_text(CORRIDOR)
    bad.write_text(WALLED)
    assert main(["map", "check", str(good)]) == 0
    assert "corridor: 4 × 2 cells, 8 states; start (0, 0), water (3, 0), pit at (2, 1)" in (
        capsys.readouterr().out
    )
    assert main(["map", "check", str(bad)]) == 1
    assert "line 2, column 11: the water cannot be reached" in capsys.readouterr().out
    url = f"sqlite:///{tmp_path / 'cli.db'}"
    assert (
        main(
            [
                "experiment",
                "create",
                "cli-map",
                "--preset",
                "local-bias",
                "--map",
                str(good),
                "--db",
                url,
            ]
        )
        == 0
    )
    assert "on the map 'corridor'" in capsys.readouterr().out
    assert (
        main(
            [
                "experiment",
                "create",
                "cli-bad",
                "--preset",
                "local-bias",
                "--map",
                str(bad),
                "--db",
                url,
            ]
        )
        == 2
    )


BEHAVIOUR = """\
+---+---+---+---+
| >   >   >   G |
+   +---+---+   +
| ^   .   .   . |
+---+---+---+---+
"""


def test_a_target_behaviour_is_previewed_taught_and_shown(client: TestClient) -> None:
    csrf = log_in(client)
    chosen = {"map_name": "corridor", "map_text": CORRIDOR}
    taught = {"behaviour_text": BEHAVIOUR, "behaviour_description": "Drive along the top."}
    preview = client.post(
        "/admin/api/maps/check", data={**chosen, **taught}, headers={"x-csrf-token": csrf}
    ).json()
    assert preview["behaviour"]["wanted"] == [
        [0, 0, "right"], [1, 0, "right"], [2, 0, "right"], [0, 1, "up"],
    ]  # fmt: skip
    bad = client.post(
        "/admin/api/maps/check",
        data={**chosen, "behaviour_text": "+---+\n", "behaviour_description": "x"},
        headers={"x-csrf-token": csrf},
    ).json()
    assert bad["problems"] == [
        "the behaviour: 1 lines where the map has 5: write the behaviour on a copy of the map"
    ]
    form = {"csrf": csrf, "preset": "continuing-task", "slug": "taught", **chosen, **taught}
    assert client.post("/admin/experiments", data=form).status_code == 200
    created = experiment(client, "taught")
    behaviours = {TaskSpec.from_dict(c.run_spec["task"]).behaviour for c in created.conditions}
    (behaviour,) = behaviours
    assert behaviour is not None and behaviour.description == "Drive along the top."
    token = enter(client, "taught")
    client.post(f"/p/{token}/consent", data={"agree": "yes"})
    first = client.get(f"/p/{token}/instructions/1").text
    assert "Your job is to teach the robot this: Drive along the top.</strong>" in first
    assert 'id="behaviour-data"' in first
    assert "find the water as fast as possible" not in first
    to_control(client, token)
    assert '"behaviour": "Drive along the top."' in client.get(f"/p/{token}").text
