"""The page's reports of its keyboard focus, of keys that are not trainer keys, and of its
display, over a real websocket (docs/protocol.md)."""

from __future__ import annotations

import time

from fastapi.testclient import TestClient
from sqlalchemy import select

from app.admin.monitor import run_state
from app.main import create_app
from kermitbot.clients import protocol as page
from kermitbot.study.models import Experiment, Participant, Press, Run, SessionEvent
from tests.app.live_helpers import start, training_steps_taken
from tests.app.settings_for_tests import make_settings

from .factories import create_short_experiment, log_in, participant, services
from .ws_driver import Trainer


def settled(trainer: Trainer, number: int) -> None:
    """Every message sent before this ping has been handled."""
    trainer.ws.send_json(page.ping(number, 5.0))
    trainer.until("pong")


def test_a_page_without_keyboard_focus_pauses_training_until_it_has_it_again(
    client: TestClient,
) -> None:
    token = start(client, max_steps=200)
    with client.websocket_connect(f"/ws/{token}") as ws:
        trainer = Trainer(ws)
        trainer.through_practice()
        trainer.train(max_steps=3)
        ws.send_json(page.focus(False, 3.0, "training"))
        settled(trainer, 1)
        (live,) = services(client).sessions.sessions.values()
        assert run_state(live.pause_reasons) == "paused: page without keyboard focus"
        time.sleep(0.2)  # a step planned before the pause is taken meanwhile
        settled(trainer, 2)  # and its message read
        count = training_steps_taken(client)
        time.sleep(0.2)  # twenty step periods
        assert training_steps_taken(client) == count
        ws.send_json(page.focus(True, 4.5, "training"))
        assert trainer.until("step")["step"] == count
    with services(client).db.session() as db:
        run = db.scalar(select(Run).where(Run.phase == "training"))
        assert run is not None
        events = db.scalars(
            select(SessionEvent).where(SessionEvent.run_id == run.id).order_by(SessionEvent.id)
        ).all()
        focus = [(e.kind, e.participant_time) for e in events if e.kind.startswith("focus")]
        assert focus == [("focus-lost", 3.0), ("focus-back", 4.5)]
        # the first pause (the last is the test's disconnection)
        assert next(e.detail for e in events if e.kind == "pause") == {"reason": "unfocused"}


def test_a_page_away_without_focus_longer_than_the_limit_is_abandoned(database_url: str) -> None:
    with TestClient(create_app(make_settings(database_url, abandon_after_s=0.3))) as app:
        token = start(app, max_steps=200)
        with app.websocket_connect(f"/ws/{token}") as ws:
            trainer = Trainer(ws)
            trainer.through_practice()
            trainer.train(max_steps=2)
            ws.send_json(page.focus(False, 3.0, "training"))
            deadline = time.monotonic() + 5
            while time.monotonic() < deadline:
                with services(app).db.session() as db:
                    if participant(db, token).stage == "abandoned":
                        break
                time.sleep(0.05)
        with services(app).db.session() as db:
            assert participant(db, token).stage == "abandoned"


def test_another_key_is_recorded_and_never_credited(client: TestClient) -> None:
    token = start(client, max_steps=200)
    with client.websocket_connect(f"/ws/{token}") as ws:
        trainer = Trainer(ws)
        trainer.through_practice()
        trainer.train(max_steps=2)
        ws.send_json(page.other_key("/", "Digit7", 3.0, "training"))
        ws.send_json(page.other_key("\x00", None, 3.1, "training"))  # not printable
        settled(trainer, 1)
    assert [e["code"] for e in trainer.errors] == ["invalid"]
    with services(client).db.session() as db:
        p = participant(db, token)
        others = db.scalars(
            select(SessionEvent).where(
                SessionEvent.participant_id == p.id, SessionEvent.kind == "other-key"
            )
        ).all()
        assert [(e.detail, e.participant_time) for e in others] == [
            ({"key": "/", "code": "Digit7"}, 3.0)
        ]
        codes = db.scalars(select(Press.code)).all()
        assert len(codes) == trainer.seq and set(codes) <= {"Slash", "KeyZ"}


def test_a_display_report_is_stored_with_the_run_it_names(client: TestClient) -> None:
    token = start(client, max_steps=200)
    with client.websocket_connect(f"/ws/{token}") as ws:
        trainer = Trainer(ws)
        trainer.through_practice()
        trainer.train(max_steps=2)
        ws.send_json(page.display(16.667, 240, "practice", device_pixel_ratio=2))
        ws.send_json(page.display(0.0, 240, "training"))  # no frame period is 0 ms
        ws.send_json(page.display(6.94, 90, "training", window_width=-1))
        settled(trainer, 1)
    assert [e["code"] for e in trainer.errors] == ["invalid", "invalid"]
    with services(client).db.session() as db:
        p = db.scalar(select(Participant).where(Participant.token == token))
        assert p is not None
        practice = db.scalar(select(Run).where(Run.phase == "practice"))
        assert practice is not None
        (stored,) = db.scalars(
            select(SessionEvent).where(
                SessionEvent.participant_id == p.id, SessionEvent.kind == "display"
            )
        ).all()
        assert stored.run_id == practice.id
        assert stored.detail == {
            "frame_period_ms": 16.667,
            "frames": 240,
            "user_agent": "Mozilla/5.0 (X11; Linux x86_64) kermitbot-client",
            "device_pixel_ratio": 2.0,
            "window_width": 1366,
            "window_height": 768,
            "screen_width": 1920,
            "screen_height": 1080,
        }


def test_an_experimenter_switches_the_keyboard_focus_exclusion_on_and_off(
    client: TestClient,
) -> None:
    create_short_experiment(client)
    csrf = log_in(client)
    settings_url = "/admin/experiments/short/settings"
    for wrong in ("soon", "-1", "nan"):
        answer = client.post(settings_url, data={"csrf": csrf, "exclude_unfocused_s": wrong})
        assert answer.status_code == 400, wrong
    client.post(settings_url, data={"csrf": csrf, "exclude_unfocused_s": "30"})
    page = client.get("/admin/experiments/short").text
    assert 'id="exclude-unfocused" type="number" min="0" step="any" value="30.0"' in page

    def stored() -> object:
        with services(client).db.session() as db:
            experiment = db.scalar(select(Experiment).where(Experiment.slug == "short"))
            assert experiment is not None
            return experiment.settings.get("exclude_unfocused_s", "unset")

    assert stored() == 30.0
    client.post(settings_url, data={"csrf": csrf, "exclude_unfocused_s": ""})
    assert stored() is None
