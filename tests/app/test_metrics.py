"""``/metrics``: closed to the public, open to an admin and to allowed addresses, and what it
counts is what happened (read back with Prometheus' own parser)."""

from __future__ import annotations

import json
import logging
import sys
import time

import pytest
from fastapi.testclient import TestClient
from prometheus_client.parser import text_string_to_metric_families
from pydantic import ValidationError

from app.live.write_health import QUIET_S
from app.log_format import JsonLines
from app.main import create_app
from app.settings import Settings
from tests.app.live_helpers import T0, in_training

from .factories import log_in, services
from .settings_for_tests import make_settings
from .test_write_failures import FailingWrites


def samples(text: str) -> dict[tuple[str, tuple[tuple[str, str], ...]], float]:
    """Every sample of an exposition, by name and labels."""
    return {
        (s.name, tuple(sorted(s.labels.items()))): s.value
        for family in text_string_to_metric_families(text)
        for s in family.samples
    }


def test_metrics_are_refused_to_the_public_and_shown_to_an_admin(database_url: str) -> None:
    with TestClient(create_app(make_settings(database_url))) as client:
        refused = client.get("/metrics")
        assert refused.status_code == 403
        assert "kermitbot" not in refused.text
        log_in(client)
        shown = client.get("/metrics")
        assert shown.status_code == 200
        assert shown.headers["content-type"].startswith("text/plain")
        values = samples(shown.text)
        assert values[("kermitbot_refusals_total", (("reason", "metrics-not-allowed"),))] == 1
        assert values[("kermitbot_live_sessions", (("phase", "training"),))] == 0


@pytest.mark.parametrize(
    ("allow", "address", "status"),
    [
        ("10.1.2.3", "10.1.2.3", 200),
        ("10.1.0.0/16", "10.1.2.3", 200),
        ("10.1.2.3, 192.168.0.0/24", "192.168.0.77", 200),
        ("10.1.2.3", "10.1.2.4", 403),
        ("", "127.0.0.1", 403),  # nothing is allowed unless configured, loopback included
    ],
)
def test_allowed_addresses_read_metrics_without_logging_in(
    database_url: str, allow: str, address: str, status: int
) -> None:
    app = create_app(make_settings(database_url, metrics_allow=allow))
    with TestClient(app, client=(address, 40000)) as client:
        assert client.get("/metrics").status_code == status


def test_a_mistaken_allow_list_is_refused_at_start() -> None:
    with pytest.raises(ValidationError, match="not an address or network"):
        Settings(metrics_allow="10.0.0.1, study.example.org")


def test_metrics_count_live_sessions_steps_commits_planning_and_refusals(
    database_url: str,
) -> None:
    with in_training(database_url, steps=4, metrics_allow="127.0.0.0/8") as (client, _, ws, tr):
        for step in range(3):
            assert tr.until("step")["step"] == step
            ws.send_json({"type": "shown", "step": step, "t": T0 + step, "phase": "training"})
        with client.websocket_connect("/ws/no-such-participant") as stranger:
            assert stranger.receive_json()["code"] == "unknown-participant"
        local = TestClient(client.app, client=("127.0.0.1", 40000))
        values = samples(local.get("/metrics").text)
    assert values[("kermitbot_live_sessions", (("phase", "training"),))] == 1
    assert values[("kermitbot_live_sessions", (("phase", "practice"),))] == 0
    # practice's 4 steps and at least training's first 3, each sent, and each chosen
    assert values[("kermitbot_step_send_lateness_seconds_count", ())] >= 7
    assert values[("kermitbot_planning_seconds_count", ())] >= 7
    assert values[("kermitbot_commit_seconds_count", ())] >= 7
    assert values[("kermitbot_refusals_total", (("reason", "unknown-participant"),))] == 1
    assert values[("kermitbot_write_failures_total", ())] == 0


def test_failed_writes_are_counted_and_the_admin_pages_say_so(
    database_url: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    failing = FailingWrites(monkeypatch)
    with in_training(database_url, steps=6) as (client, _, ws, trainer):
        health = services(client).recorder.health
        now = [time.time()]
        health.clock = lambda: now[0]  # the outage's time is the test's
        log_in(client)
        assert 'id="database-writes"' not in client.get("/admin").text
        assert trainer.until("step")["step"] == 0
        failing.on = True
        ws.send_json({"type": "shown", "step": 0, "t": T0, "phase": "training"})
        assert trainer.until("error")["code"] == "saving"
        during = client.get("/admin").text  # other writes succeed meanwhile: not yet over
        assert "Database writes have been failing since" in during
        assert "database or disk is full" in during
        failing.on = False
        now[0] += QUIET_S
        ws.send_json({"type": "shown", "step": 0, "t": T0, "phase": "training"})
        trainer.until("step")
        trainer.until("step")  # written after the quiet time: the outage is over
        values = samples(client.get("/metrics").text)
        after = client.get("/admin/sessions").text
    assert "Database writes failed from" in after and "Sessions went on" in after
    assert values[("kermitbot_write_failures_total", ())] >= 1
    assert values[("kermitbot_write_retries_total", (("kind", "group"),))] >= 1


def test_json_log_lines_carry_the_message_and_the_traceback() -> None:
    try:
        raise OSError("disk full")
    except OSError:
        record = logging.LogRecord(
            "app.live",
            logging.ERROR,
            __file__,
            1,
            "writes of %s failed",
            ("steps",),
            sys.exc_info(),
        )
    line = JsonLines().format(record)
    assert "\n" not in line
    entry = json.loads(line)
    assert entry["level"] == "ERROR" and entry["logger"] == "app.live"
    assert entry["message"] == "writes of steps failed"
    assert "OSError: disk full" in entry["exception"]
    assert entry["time"].endswith("+00:00")
