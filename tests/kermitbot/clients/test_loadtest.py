"""A small load test as a test of correctness (no loss, no duplicates), not of speed."""

from __future__ import annotations

from app.main import prepare_database
from app.settings import Settings
from kermitbot.clients.loadtest import run_loadtest
from kermitbot.harness.live_server import live_server


def test_small_load_test_loses_and_duplicates_nothing(sqlite_url: str) -> None:
    prepare_database(Settings(database_url=sqlite_url)).dispose()
    # the study's pause after the water, 1.25 steps, kept in proportion to the short step so
    # that every participant is through driving and practice before the window opens
    with live_server(
        sqlite_url, step_ms="100", episode_end_pause_ms="125", practice_steps="20"
    ) as base:
        report = run_loadtest(
            [base],
            "demo",
            participants=50,
            duration=10.0,
            processes=2,
            server_pids=[],
            run_id="ci",
            settle_s=2.0,
            wait_for_training_s=120.0,  # the window opens once all are in training
        )
    assert report["failed_participants"] == 0, report["failures"]
    assert report["step_intervals"] > 50 * 50  # every participant stepped all through the window
    assert report["presses_sent"] > 50
    assert report["presses_lost"] == 0 and report["presses_duplicated"] == 0
    assert report["training_when_measured"] == 50  # all measured in training, none arriving
