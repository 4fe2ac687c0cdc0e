"""The page's own reports, per participant: keyboard focus, other keys, browser and display,
and the exclusion an experimenter can switch on, on hand-built session events."""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

import pytest
from sqlalchemy import select

from analysis.metrics import participant_metrics
from analysis.page_reports import browser_family, page_report, unfocused_limit
from kermitbot.cli.analysis import main as analysis_main
from kermitbot.study.database import Database
from kermitbot.study.models import Run, SessionEvent
from tests.analysis.test_metrics import WHOLE_RUN, presses, tables
from tests.analysis.test_report import simulated

TRAINING = {"id": 7, "end_participant_time": 23.0}
PRACTICE_DISPLAY = {"frame_period_ms": 16.667, "user_agent": "Firefox/153.0", "frames": 90}


def event(kind: str, t: float | None, run_id: int = 7, **detail: Any) -> dict[str, Any]:
    return {"kind": kind, "participant_time": t, "run_id": run_id, "detail": detail}


def test_focus_is_counted_and_timed_to_its_return_or_the_runs_end() -> None:
    events = [
        event("focus-lost", 10.0),
        event("focus-back", 12.5),
        event("other-key", 13.0, key="/", code="Digit7"),
        event("focus-lost", 20.0),  # never back: until the run ended, at 23
        event("focus-lost", 15.0, run_id=6),  # practice: not training's
    ]
    report = page_report(events, TRAINING)
    assert (report.focus_losses, report.unfocused_s, report.other_keys) == (2, 5.5, 1)
    assert report.display is None and report.browser is None


def test_a_run_without_its_own_display_report_takes_the_practice_runs() -> None:
    practice = event("display", None, run_id=6, **PRACTICE_DISPLAY)
    assert page_report([practice], TRAINING, fallback_run_id=6).frame_period_ms == 16.667
    own = event("display", None, frame_period_ms=6.944, user_agent="x Chrome/156.0 Safari/537.36")
    report = page_report([practice, own], TRAINING, fallback_run_id=6)
    assert (report.frame_period_ms, report.browser) == (6.944, "Chrome")


@pytest.mark.parametrize(
    ("user_agent", "family"),
    [
        ("Mozilla/5.0 (X11; Linux x86_64; rv:153.0) Gecko/20100101 Firefox/153.0", "Firefox"),
        (
            "Mozilla/5.0 (Windows NT 10.0; Win64; x64) AppleWebKit/537.36 (KHTML, like Gecko) "
            "Chrome/156.0.0.0 Safari/537.36",
            "Chrome",
        ),
        (
            "Mozilla/5.0 (Windows NT 10.0; Win64; x64) AppleWebKit/537.36 (KHTML, like Gecko) "
            "Chrome/156.0.0.0 Safari/537.36 Edg/156.0.0.0",
            "Edge",
        ),
        (
            "Mozilla/5.0 (Macintosh; Intel Mac OS X 10_15_7) AppleWebKit/605.1.15 (KHTML, like "
            "Gecko) Version/18.2 Safari/605.1.15",
            "Safari",
        ),
        ("Mozilla/5.0 (X11; Linux x86_64) AppleWebKit/605.1.15 (KHTML, like Gecko)", "WebKit"),
        ("curl/8.0", None),
        (None, None),
    ],
)
def test_the_browser_is_named_from_its_user_agent(user_agent: str | None, family: str) -> None:
    assert browser_family(user_agent) == family


def test_an_experiment_can_exclude_pages_without_focus_beyond_a_limit() -> None:
    assert unfocused_limit({}) is None and unfocused_limit('{"exclude_unfocused_s": 30}') == 30
    goals = [(18, "goal"), (20, "goal")]
    data = tables(
        ({}, goals, presses(1, [1] * 10), "steps"),
        ({}, goals, presses(2, [1] * 10), "steps"),
    )
    data.rows["experiments"][0]["settings"] = {"exclude_unfocused_s": 3}
    data.rows["runs"] += [{"id": 11, "participant_id": 1, "phase": "practice"}]
    data.rows["session_events"] = [
        {"participant_id": 1, **event("focus-lost", 100.0, run_id=1)},
        {"participant_id": 1, **event("focus-back", 101.5, run_id=1)},
        {"participant_id": 1, **event("display", None, run_id=11, **PRACTICE_DISPLAY)},
        {"participant_id": 2, **event("focus-lost", 100.0, run_id=2)},
        {"participant_id": 2, **event("focus-back", 104.0, run_id=2)},
    ]
    first, second = participant_metrics(data, WHOLE_RUN, include_simulated=False)
    assert (first.focus_losses, first.unfocused_s, first.excluded) == (1, 1.5, None)
    assert (first.browser, first.frame_period_ms) == ("Firefox", 16.667)
    assert (second.unfocused_s, second.excluded) == (4.0, "without keyboard focus (> 3 s)")
    # switched off, nobody is excluded for it
    data.rows["experiments"][0]["settings"] = {}
    assert [m.excluded for m in participant_metrics(data, WHOLE_RUN, False)] == [None, None]


def test_the_report_shows_the_pages_reports_from_the_database_and_an_export(
    database_url: str, tmp_path: Path
) -> None:
    slug = simulated(database_url, "continuing-task", per_condition=1, seed=3)
    db = Database(database_url)
    with db.transaction() as session:
        run = session.scalars(select(Run).where(Run.phase == "training").order_by(Run.id)).first()
        assert run is not None
        for kind, t, detail in [
            ("focus-lost", 50.0, {}),
            ("focus-back", 52.5, {}),
            ("other-key", 53.0, {"key": "/", "code": "Digit7"}),
            ("display", None, {**PRACTICE_DISPLAY, "device_pixel_ratio": 2.0}),
        ]:
            session.add(
                SessionEvent(
                    participant_id=run.participant_id,
                    run_id=run.id,
                    kind=kind,
                    server_time=1.0,
                    participant_time=t,
                    detail=detail,
                )
            )
        participant_id = run.participant_id
    db.dispose()
    export = tmp_path / "export"
    assert (
        analysis_main(["export", "--db", database_url, "--experiment", slug, "--out", str(export)])
        == 0
    )
    for source in (["--db", database_url, "--experiment", slug], ["--export", str(export)]):
        out = tmp_path / source[0].strip("-")
        assert (
            analysis_main(["report", *source, "--out", str(out), "--include-simulated", "--quiet"])
            == 0
        )
        with (out / "participants.csv").open() as handle:
            rows = {int(r["participant_id"]): r for r in csv.DictReader(handle)}
        row = rows[participant_id]
        assert (row["focus_losses"], row["unfocused_s"], row["other_keys"]) == ("1", "2.5", "1")
        assert (row["browser"], row["frame_period_ms"], row["device_pixel_ratio"]) == (
            "Firefox",
            "16.667",
            "2.0",
        )
        assert all(r["browser"] == "" for pid, r in rows.items() if pid != participant_id)
        report = (out / "report.md").read_text()
        assert "## Browsers, displays and keyboard focus" in report
        assert "| Firefox | 1 | 16.67 ms (60 Hz) | 1 of 1 | 2.5 s | 1 |" in report
