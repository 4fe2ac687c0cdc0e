"""aVI-TAMER plans on the manager's planning threads, at a lower priority than the event loop,
and a run planned that way is the run its log replays to."""

from __future__ import annotations

import os
import sys
import threading

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import select

from agent.config import LearnerConfig
from agent.engine import LearnerEngine, RunSpec, StopRule
from agent.gridworld import TaskSpec
from agent.planners.uct import UctValueIteration
from agent.presets import ConditionSpec
from app.live.runs import rebuild
from app.main import create_app
from kermitbot.study.models import Run, Step
from tests.app.settings_for_tests import make_settings

from .factories import services, start_in_one_condition
from .ws_driver import Trainer


def test_planning_threads_run_below_the_event_loop(client: TestClient) -> None:
    pool = services(client).sessions.planners
    niceness = pool.submit(lambda: os.getpriority(os.PRIO_PROCESS, threading.get_native_id()))
    assert niceness.result(timeout=5) == os.getpriority(os.PRIO_PROCESS, 0) + 10


def test_a_server_process_switches_threads_at_its_interval_and_restores_it(
    database_url: str,
) -> None:
    before = sys.getswitchinterval()
    settings = make_settings(database_url, switch_interval_ms=0.5)
    with TestClient(create_app(settings, server_process=True)) as client:
        assert client.get("/healthz").status_code == 200
        assert sys.getswitchinterval() == pytest.approx(0.0005)
    assert sys.getswitchinterval() == before
    with TestClient(create_app(settings)):  # an app made by a test leaves it alone
        assert sys.getswitchinterval() == before


def test_avi_steps_are_planned_off_the_loop_and_replay_exactly(
    database_url: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    planned_on: set[str] = set()
    plan = UctValueIteration.plan

    def recording_plan(self: UctValueIteration, *args: object) -> int:
        planned_on.add(threading.current_thread().name)
        return plan(self, *args)  # type: ignore[arg-type]

    monkeypatch.setattr(UctValueIteration, "plan", recording_plan)
    learner = LearnerConfig(algorithm="avi", avi_trajectories_per_step=200)
    condition = ConditionSpec("avi", RunSpec(TaskSpec(), learner, StopRule(40, None)))
    with TestClient(create_app(make_settings(database_url, step_ms=20))) as client:
        token = start_in_one_condition(client, "avi", condition)
        with client.websocket_connect(f"/ws/{token}") as ws:
            trainer = Trainer(ws)
            trainer.through_practice()
            trainer.train(press_every=2, value=-1)  # presses land while steps are planned
        live_threads = set(planned_on)
        with services(client).db.session() as db:
            run = db.scalar(select(Run).where(Run.phase == "training"))
            assert run is not None and run.final_snapshot is not None
            stored = db.scalars(select(Step).where(Step.run_id == run.id)).all()
            assert len(stored) == 40
            assert {s.td_updates for s in stored} == {200 * 40}  # each step's planning, stored
            opened = rebuild(db, run)
            assert isinstance(opened.engine, LearnerEngine)
            opened.engine.end(run.end_participant_time)
            snapshot = opened.engine.learner.snapshot()
            assert snapshot["weights"] == run.final_snapshot["weights"]
            assert snapshot["planner"] == run.final_snapshot["planner"]
    assert live_threads and all(name.startswith("planner") for name in live_threads)
