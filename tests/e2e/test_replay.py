"""Replay of a logged run on the admin page, in Chromium: the robot stands where the stored
steps put it, and the values drawn are those of an independent replay in Python (the logged
moves forced on a fresh learner, ``agent.replay.drive_logged_moves``)."""

from __future__ import annotations

from pathlib import Path

import pytest
from sqlalchemy import select

from agent.engine import RunSpec
from agent.gridworld import make_task
from agent.learner import Learner
from agent.replay import drive_logged_moves
from app.live.runs import as_row
from app.main import prepare_database
from app.settings import Settings
from kermitbot.harness.browser import launch
from kermitbot.harness.live_server import live_server
from kermitbot.simulation.study import simulate_experiment
from kermitbot.study.database import Database
from kermitbot.study.models import AuditEntry, Press, Run, Step

pytestmark = pytest.mark.browser

PASSWORD = "replay test password"
LOOKED_AT = (0, 17, 120)


def python_replay(db: Database, run_id: int) -> tuple[list[Step], dict[int, list[float]]]:
    """The stored steps, and the state values after each of the steps looked at."""
    with db.session() as session:
        run = session.get(Run, run_id)
        assert run is not None
        steps = list(
            session.scalars(select(Step).where(Step.run_id == run_id).order_by(Step.index))
        )
        presses = list(session.scalars(select(Press).where(Press.run_id == run_id)))
        spec = RunSpec.from_dict(run.run_spec)
        seed = run.seed
    task = make_task(spec.task)
    learner = Learner(task, spec.learner, seed, spec.timing)
    values: dict[int, list[float]] = {}
    rows = [as_row(s) for s in steps], [as_row(p) for p in presses]
    for index, _ in enumerate(drive_logged_moves(task, [learner], *rows)):
        if index in LOOKED_AT:
            values[index] = learner.state_values().tolist()
    return steps, values


def test_a_logged_run_plays_back_as_it_was_stored(tmp_path: Path) -> None:
    from playwright.sync_api import expect, sync_playwright

    url = f"sqlite:///{tmp_path / 'replay.db'}"
    db = prepare_database(Settings(database_url=url, admin_password=PASSWORD, demo_study=False))
    simulate_experiment(db, "continuing-task", 1, "crowd", 4, slug="r", progress=False)
    with db.session() as session:
        run_id = session.scalars(select(Run.id).where(Run.phase == "training")).first()
    assert run_id is not None
    steps, values = python_replay(db, run_id)
    with live_server(url, admin_password=PASSWORD) as base, sync_playwright() as p:
        browser = launch(p)
        page = browser.new_page(viewport={"width": 1280, "height": 900})
        errors: list[str] = []
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.goto(f"{base}/admin/login")
        page.fill("input[name=username]", "admin")
        page.fill("input[name=password]", PASSWORD)
        page.click("#login")
        page.goto(f"{base}/admin/experiments/r/participants")
        page.locator(".replay-link").first.click()
        expect(page.locator("#replay")).to_have_attribute("data-ready", "yes", timeout=20_000)
        for index in LOOKED_AT:
            page.evaluate(
                "i => { const s = document.getElementById('scrubber'); s.value = i;"
                " s.dispatchEvent(new Event('input')); }",
                index,
            )
            stored = steps[index]
            expect(page.locator("#robot")).to_have_attribute(
                "data-cell", f"{stored.next_x},{stored.next_y}"
            )
            drawn = page.eval_on_selector_all(
                ".heat .value", "cells => cells.map(c => Number(c.dataset.value))"
            )
            assert drawn == pytest.approx(values[index], abs=1e-6)
        # played at 16×, the robot moves on by itself
        page.select_option("#speed", "16")
        page.click("#play")
        expect(page.locator("#replay")).not_to_have_attribute("data-step", str(LOOKED_AT[-1]))
        assert errors == []
        browser.close()
    with db.session() as session:
        viewed = session.scalars(select(AuditEntry).where(AuditEntry.action == "replay-viewed"))
        assert [e.detail.get("run_id") for e in viewed] == [run_id]
    db.dispose()
