"""The trainer's keys per experiment: physical keys, validated, stored, on the pages, and
stored with every press as both the key typed and the physical key."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import select

from kermitbot.study.models import Experiment, Participant, Press
from kermitbot.study.press_keys import PressKeys, keys_of

from .factories import create_short_experiment, enter, log_in, services, to_control
from .ws_driver import Trainer


def test_keys_are_two_different_known_physical_keys() -> None:
    assert (PressKeys().reward_label, PressKeys().punish_label) == ("/", "z")
    with pytest.raises(ValueError, match="different"):
        PressKeys("KeyZ", "KeyZ")
    with pytest.raises(ValueError, match="ArrowUp"):
        PressKeys("ArrowUp", "KeyZ")
    assert keys_of({}) == PressKeys()
    assert keys_of({"feedback_keys": {"reward": "KeyM", "punish": "KeyX"}}).reward_label == "m"


def test_the_admin_chooses_the_keys_and_the_pages_use_them(client: TestClient) -> None:
    create_short_experiment(client)
    csrf = log_in(client)
    same = client.post(
        "/admin/experiments/short/settings",
        data={"csrf": csrf, "reward_key": "KeyX", "punish_key": "KeyX"},
    )
    assert same.status_code == 400 and "different" in same.text
    saved = client.post(
        "/admin/experiments/short/settings",
        data={"csrf": csrf, "reward_key": "KeyM", "punish_key": "KeyX"},
    )
    assert saved.status_code == 200
    with services(client).db.session() as db:
        experiment = db.scalar(select(Experiment).where(Experiment.slug == "short"))
        assert experiment is not None
        assert keys_of(experiment.settings) == PressKeys("KeyM", "KeyX")
    token = enter(client, "short")
    client.post(f"/p/{token}/consent", data={"agree": "yes"})
    keys_page = client.get(f"/p/{token}/instructions/2").text
    assert '<kbd data-code="KeyM">m</kbd>' in keys_page
    assert '<kbd data-code="KeyX">x</kbd>' in keys_page
    to_control(client, token)
    task = client.get(f"/p/{token}").text
    assert 'data-reward-code="KeyM"' in task and 'data-punish-code="KeyX"' in task
    with services(client).db.session() as db:
        pid = db.scalar(select(Participant.id).where(Participant.token == token))
    watch = client.get(f"/admin/watch/{pid}").text  # the admin sees the presses as typed
    assert 'data-reward-key="m" data-punish-key="x"' in watch
    assert '"not_logged_in": 4401' in watch  # the close code the watch page stops after


def test_a_press_is_stored_with_the_key_typed_and_the_physical_key(client: TestClient) -> None:
    create_short_experiment(client)
    token = enter(client, "short")
    to_control(client, token)
    with client.websocket_connect(f"/ws/{token}") as ws:
        trainer = Trainer(ws)
        trainer.through_practice()
        trainer.train(max_steps=4, press_every=1)
    with services(client).db.session() as db:
        stored = {(f.key, f.code, f.value) for f in db.scalars(select(Press))}
    assert stored <= {("/", "Slash", 1.0), ("z", "KeyZ", -1.0)} and stored
