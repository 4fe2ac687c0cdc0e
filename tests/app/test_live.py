"""The live driver over a real websocket: journey, protocol errors, pauses, restarts, replay."""

from __future__ import annotations

import asyncio
import time
from collections import deque
from collections.abc import Callable
from typing import Any, cast

import numpy as np
import pytest
from fastapi.testclient import TestClient
from sqlalchemy import func, select

from agent.config import LearnerConfig
from agent.engine import LearnerEngine, RunSpec, StopRule
from agent.gridworld import ACTIONS, Task, TaskSpec, make_task, optimal_actions
from agent.presets import ConditionSpec
from app.live.participant import LiveParticipant
from app.live.protocol import PROTOCOL_VERSION
from app.live.runs import rebuild
from app.live.schedule import Moment, StepSchedule
from app.main import create_app
from app.settings import Settings
from kermitbot.clients.protocol import task_shown
from kermitbot.study.models import Assignment, Credit, Press, Run, SessionEvent, Step
from tests.app.live_helpers import start, training_steps_taken, wait_for_event
from tests.app.settings_for_tests import make_settings

from .factories import (
    create_short_experiment,
    enter,
    participant,
    services,
    start_in_one_condition,
)
from .log_checks import replay_stored
from .ws_driver import Trainer


def test_whole_journey_is_recorded(client: TestClient) -> None:
    token = start(client)
    with client.websocket_connect(f"/ws/{token}") as ws:
        trainer = Trainer(ws)
        assert trainer.drive_control()["next"] == "practice"
        practice = trainer.train()
        assert practice["phase"] == "practice" and practice["next"] == "training"
        assert practice["hello"]["map"]["name"] == "practice"
        training = trainer.train(press_every=2)
        assert training["phase"] == "training" and training["next"] == "survey"
        assert training["url"] == f"/p/{token}"
        trainer.settle()
    with services(client).db.session() as db:
        p = participant(db, token)
        assert p.stage == "survey" and p.condition_id is not None
        runs = {r.phase: r for r in db.scalars(select(Run).where(Run.participant_id == p.id))}
        assert set(runs) == {"control", "practice", "training"}
        assert runs["control"].goals == 2 and runs["control"].steps == 38
        assert runs["practice"].steps == 4
        # each stepped run records the clock it was driven at (the test's settings)
        timing = {"step_s": 0.01, "episode_end_pause_s": 0.0125}
        assert runs["practice"].run_spec["timing"] == runs["training"].run_spec["timing"] == timing
        assert "timing" not in runs["control"].run_spec
        train = runs["training"]
        assert train.end_reason == "steps" and train.steps == 12
        assert train.final_snapshot is not None and train.condition_id == p.condition_id
        steps = db.scalars(select(Step).where(Step.run_id == train.id).order_by(Step.index)).all()
        assert [s.index for s in steps] == list(range(12))
        assert all(s.shown_time is not None for s in steps)
        presses = db.scalars(select(Press).where(Press.run_id == train.id)).all()
        assert len(presses) == 6 and all(f.participant_time > 1e9 for f in presses)
        full_credit = 0
        for press in presses:
            shares = db.scalars(
                select(Credit.share).where(Credit.run_id == train.id, Credit.press_seq == press.seq)
            ).all()
            if press.ordinal is None:
                # This fake trainer's clock runs 80 times faster than the server's 10 ms steps;
                # when the server runs ahead, presses can arrive after the run ended: they are
                # kept, not credited.
                assert shares == []
                continue
            if not shares:
                # The fake trainer fell behind: the run's last step was taken and the run
                # ended before the next step was reported shown, so this step's interval
                # closed at the estimated end time, before the press's delay window.
                assert press.ordinal > steps[-1].ordinal
                later = steps[press.step_on_screen + 1].shown_ordinal
                assert later is None or later > press.ordinal
                continue
            if press.step_on_screen >= 10:
                # the run's end closes the last steps' intervals at the estimated end time
                assert sum(shares) <= 1.0 + 1e-9
                continue
            # pressed 0.5 s after the step was shown: its whole delay window [0.1, 0.35] s after
            # the step appeared lies in that step (epoch-second floats: ~1e-7 s resolution)
            assert len(shares) == 1 and shares[0] == pytest.approx(1.0, abs=1e-5)
            full_credit += 1
        assert full_credit >= 3
        kinds = set(
            db.scalars(select(SessionEvent.kind).where(SessionEvent.participant_id == p.id))
        )
        assert {"entered", "consent", "connect", "assigned", "run-opened", "run-ended"} <= kinds


def test_steps_are_committed_before_they_are_sent(client: TestClient) -> None:
    token = start(client, max_steps=30)
    with client.websocket_connect(f"/ws/{token}") as ws:
        trainer = Trainer(ws)
        trainer.drive_control()
        trainer.until("hello")
        ws.send_json({"type": "ready"})
        for _ in range(4):  # the practice run's 4 steps
            step = trainer.until("step")
            with services(client).db.session() as db:
                indexes = db.scalars(
                    select(Step.index).join(Run).where(Run.phase == "practice")
                ).all()
            assert step["step"] in indexes


def test_bad_messages_get_error_replies_are_recorded_and_the_run_goes_on(
    client: TestClient,
) -> None:
    token = start(client)
    with client.websocket_connect(f"/ws/{token}") as ws:
        trainer = Trainer(ws)
        trainer.until("hello")
        ws.send_text("{not json")
        assert trainer.until("error")["code"] == "bad-json"
        ws.send_text("x" * 10_000)
        assert trainer.until("error")["code"] == "too-large"
        ws.send_bytes(b'{"type": 7}')
        assert trainer.until("error")["code"] == "invalid"
        ws.send_json({"type": "press", "seq": 1, "value": 1, "key": "/", "t": 1.0, "step": 0})
        assert trainer.until("error")["code"] == "out-of-phase"  # no learning while driving
        ws.send_json({"type": "move", "action": "left"})
        assert trainer.until("error")["code"] == "paused"  # Start not pressed yet
        ws.send_json({"type": "ping", "id": 5, "t": 2.0})
        assert trainer.until("pong")["id"] == 5
        ws.send_json({"type": "ready"})
        ws.send_json({"type": "move", "action": "left"})
        assert trainer.until("step")["cell"] == [3, 0]
    with services(client).db.session() as db:
        errors = db.scalars(
            select(SessionEvent.detail).where(SessionEvent.kind == "protocol-error")
        ).all()
        assert [e["code"] for e in errors] == [
            "bad-json",
            "too-large",
            "invalid",
            "out-of-phase",
            "paused",
        ]


def test_a_page_of_the_earlier_protocol_is_sent_to_reload_itself(client: TestClient) -> None:
    token = start(client)
    with client.websocket_connect(f"/ws/{token}") as ws:
        trainer = Trainer(ws)
        assert trainer.until("hello")["v"] == PROTOCOL_VERSION == 3
        earlier = [
            {"v": 1, "type": "feedback", "seq": 1, "value": 1, "key": "/", "t": 1.0, "step": 0},
            {"v": 2, "type": "clock", "t": 1.0},  # protocol 2's clock report of every step
        ]
        for old in earlier:
            ws.send_json(old)
            assert trainer.until("error")["code"] == "old-page"
            assert trainer.until("redirect")["url"] == f"/p/{token}"  # the page, loaded afresh
        ws.send_json({"v": PROTOCOL_VERSION, "type": "ping", "id": 1, "t": 2.0})
        assert trainer.until("pong")["id"] == 1  # the socket and the session go on


def test_duplicate_and_auto_repeat_presses(client: TestClient) -> None:
    token = start(client, max_steps=6)
    with client.websocket_connect(f"/ws/{token}") as ws:
        trainer = Trainer(ws)
        trainer.drive_control()
        trainer.train()  # practice
        trainer.until("hello")
        ws.send_json({"type": "ready"})
        step = trainer.until("step")
        press = {
            "type": "press",
            "seq": 900,
            "value": 1,
            "key": "/",
            "t": 5.0,
            "step": step["step"],
        }
        ws.send_json(press)
        ws.send_json(press)  # resent after a reconnect, say
        ws.send_json({**press, "seq": 901, "repeat": True})
        ws.send_json({**press, "seq": 902, "step": 99})
        acks = [trainer.until("ack")["seq"] for _ in range(3)]
        assert acks == [900, 900, 901]
        assert trainer.until("error")["code"] == "unknown-step"
        trainer.until("run_end")
    with services(client).db.session() as db:
        rows = db.scalars(
            select(Press).join(Run).where(Run.phase == "training").order_by(Press.seq)
        ).all()
        assert [(f.seq, f.auto_repeat, f.ordinal is None) for f in rows] == [
            (900, False, False),
            (901, True, True),
        ]
        repeat_credit = db.scalar(
            select(func.count()).select_from(Credit).where(Credit.press_seq == 901)
        )
        assert repeat_credit == 0


def test_a_run_rebuilt_by_another_process_goes_on_without_asking_to_start_again(
    database_url: str,
) -> None:
    settings = make_settings(database_url, step_ms=20)
    with TestClient(create_app(settings)) as first:
        token = start(first, max_steps=40)
        with first.websocket_connect(f"/ws/{token}") as ws:
            trainer = Trainer(ws)
            trainer.through_practice()
            trainer.train(max_steps=5)
        wait_for_event(first, "disconnect")
        with services(first).db.session() as db:
            before = db.scalar(
                select(func.max(Step.index)).join(Run).where(Run.phase == "training")
            )
    assert before is not None
    second = TestClient(create_app(settings))  # another process, same database
    with second, second.websocket_connect(f"/ws/{token}") as ws:
        trainer = Trainer(ws)
        hello = trainer.until("hello")
        assert hello["phase"] == "training" and hello["started"] is True
        assert hello["last_step"]["step"] == before
        ws.send_json({"type": "ready"})  # what the page sends on a started run's hello
        assert trainer.until("step")["step"] == before + 1


def test_disconnect_pauses_and_reconnect_resumes_at_the_same_step(client: TestClient) -> None:
    token = start(client, max_steps=40)
    with client.websocket_connect(f"/ws/{token}") as ws:
        trainer = Trainer(ws)
        trainer.through_practice()
        trainer.train(max_steps=5)
    wait_for_event(client, "pause")
    # a step may have been taken while the connection went down: the last is the engine's,
    # once the log's writer has stored it
    before = training_steps_taken(client) - 1
    deadline = time.monotonic() + 10
    while last_stored_training_step(client) != before:
        assert time.monotonic() < deadline, "the last step taken was never stored"
        time.sleep(0.02)
    time.sleep(0.3)  # 30 steps' worth of time away
    assert training_steps_taken(client) - 1 == before
    assert last_stored_training_step(client) == before
    with client.websocket_connect(f"/ws/{token}") as ws:
        trainer = Trainer(ws)
        hello = trainer.until("hello")
        assert hello["phase"] == "training" and hello["started"] is True
        assert hello["last_step"]["step"] == before
        ws.send_json({"type": "ready"})
        assert trainer.until("step")["step"] == before + 1
    with services(client).db.session() as db:
        kinds = db.scalars(select(SessionEvent.kind).order_by(SessionEvent.id)).all()
        assert "disconnect" in kinds and "reconnect" not in kinds and kinds.count("connect") == 2
        assert "pause" in kinds and "resume" in kinds


def last_stored_training_step(client: TestClient) -> int | None:
    with services(client).db.session() as db:
        step: int | None = db.scalar(
            select(func.max(Step.index)).join(Run).where(Run.phase == "training")
        )
        return step


def test_hidden_page_pauses_stepping(client: TestClient) -> None:
    token = start(client, max_steps=200)
    with client.websocket_connect(f"/ws/{token}") as ws:
        trainer = Trainer(ws)
        trainer.through_practice()
        trainer.train(max_steps=3)
        ws.send_json({"type": "visibility", "hidden": True, "t": 3.0})
        time.sleep(0.2)
        ws.send_json({"type": "ping", "id": 1, "t": 3.1})
        trainer.until("pong")
        count = training_steps_taken(client)
        time.sleep(0.2)
        assert training_steps_taken(client) == count
        ws.send_json({"type": "visibility", "hidden": False, "t": 3.5})
        assert trainer.until("step")["step"] == count


def test_the_engine_is_paused_with_the_session_and_the_log_replays_its_pauses(
    client: TestClient,
) -> None:
    token = start(client, max_steps=8)
    with client.websocket_connect(f"/ws/{token}") as ws:
        trainer = Trainer(ws)
        trainer.through_practice()
        trainer.train(max_steps=3)
        session = next(iter(services(client).sessions.sessions.values()))
        assert session.run is not None and not session.run.engine.paused
        ws.send_json({"type": "visibility", "hidden": True, "t": 3.0})
        ws.send_json({"type": "ping", "id": 1, "t": 3.1})
        trainer.until("pong")
        assert session.run.engine.paused
        ws.send_json({"type": "visibility", "hidden": False, "t": 3.5})
        ws.send_json({"type": "ping", "id": 2, "t": 3.6})
        trainer.until("pong")
        assert not session.run.engine.paused
        assert trainer.answer()["type"] == "run_end"
        trainer.settle()
    with services(client).db.session() as db:
        run = db.scalar(select(Run).where(Run.phase == "training"))
        assert run is not None and run.final_snapshot is not None
        logged = db.scalars(
            select(SessionEvent.kind).where(
                SessionEvent.run_id == run.id, SessionEvent.kind.in_(("pause", "resume"))
            )
        ).all()
        assert logged.count("pause") >= 1 and logged.count("resume") >= 2
        engine, outputs = replay_stored(db, run)
        assert engine.learner.snapshot()["weights"] == run.final_snapshot["weights"]
        assert len(outputs) == run.steps + 1


def test_steps_keep_to_a_drift_free_schedule(database_url: str) -> None:
    """Step k is sent at start + k·step: the typical interval is the step period itself, not
    the period plus the time a step takes to be chosen and committed (a loop sleeping one
    period after each step would be late by that much more at every step). The median keeps
    a busy machine's few late steps out; a margin of 2 ms, as a loaded machine's median was
    measured 1.4 ms over. (The rule itself is tested on a fake clock:
    ``tests/app/test_schedule.py``.)"""
    with TestClient(create_app(make_settings(database_url, step_ms=40))) as client:
        token = start(client, max_steps=60)
        with client.websocket_connect(f"/ws/{token}") as ws:
            trainer = Trainer(ws)
            trainer.through_practice()
            trainer.train()
    sent = [m["server_time"] for m in trainer.steps if m["phase"] == "training"]
    intervals_ms = np.diff(sent) * 1000
    assert len(intervals_ms) == 59
    assert abs(float(np.median(intervals_ms)) - 40.0) < 2.0, intervals_ms


def shortest_path_judge(task: Task) -> Callable[[dict[str, Any]], int]:
    """+1 for a move along a shortest path to the water, -1 for any other."""
    best = optimal_actions(task)

    def judge(step: dict[str, Any]) -> int:
        state = task.state_of(tuple(step["prev"]))
        return 1 if ACTIONS.index(step["action"]) in best[state] else -1

    return judge


def test_after_the_water_the_robot_rests_then_restarts_as_in_the_study(
    database_url: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """After a move into the water: the page is told to draw the start after one period and the
    pause, and the schedule is given two periods and the pause until the next move
    (``agent.timing``); after any other move, one period. The schedule keeps those intervals on
    its own clock (``tests/app/test_schedule.py``, on a fake clock); here, what it is told."""
    given: list[tuple[float, bool]] = []
    sent = StepSchedule.sent

    def recording(
        self: StepSchedule, now: float, pauses: int, interval: float, last: bool
    ) -> Moment:
        given.append((interval, last))
        return sent(self, now, pauses, interval, last)

    monkeypatch.setattr(StepSchedule, "sent", recording)
    settings = make_settings(database_url, step_ms=50, episode_end_pause_ms=250)
    small = TaskSpec(map_name="practice")  # the water is 6 moves away: reached within steps
    greedy_on_reward = LearnerConfig(gamma=0.0)
    condition = ConditionSpec("tamer", RunSpec(small, greedy_on_reward, StopRule(120, 3)))
    with TestClient(create_app(settings)) as client:
        token = start_in_one_condition(client, "water", condition)
        with client.websocket_connect(f"/ws/{token}") as ws:
            trainer = Trainer(ws)
            trainer.through_practice()
            trainer.train(judge=shortest_path_judge(make_task(small)))
    training = [m for m in trainer.steps if m["phase"] == "training"]
    intervals = [interval for interval, _ in given[-len(training) :]]
    assert len(given) >= len(training) > 6  # practice's steps came first
    assert any(m["goal"] for m in training), "the agent never reached the water"
    for m, interval in zip(training, intervals, strict=True):
        assert m["start_drawn_after_ms"] == (300 if m["goal"] else None)
        assert interval == pytest.approx(0.35 if m["goal"] else 0.05)
    assert [last for _, last in given[-len(training) :]] == [False] * (len(training) - 1) + [True]


async def new_future() -> asyncio.Future[None]:
    return asyncio.get_running_loop().create_future()


def test_no_step_is_taken_while_the_page_is_not_taking_its_messages(client: TestClient) -> None:
    token = start(client, max_steps=200)
    with client.websocket_connect(f"/ws/{token}") as ws:
        trainer = Trainer(ws)
        trainer.through_practice()
        trainer.train(max_steps=3)
        session = next(iter(services(client).sessions.sessions.values()))
        assert client.portal is not None
        draining = client.portal.call(new_future)
        # what a send the socket could not take leaves behind (see LiveParticipant.send)
        session.channel.backlog = (cast(Any, session.channel.ws), deque(), draining)
        time.sleep(0.05)
        count = training_steps_taken(client)
        time.sleep(0.2)  # 20 steps' worth
        assert training_steps_taken(client) == count
        session.channel.backlog = None  # drained
        client.portal.call(draining.set_result, None)
        while (step := trainer.until("step"))["step"] < count:
            pass
        assert step["step"] == count


def test_a_restarted_server_rebuilds_the_run_from_the_log(settings: Settings) -> None:
    with TestClient(create_app(settings)) as first:
        token = start(first, max_steps=40)
        with first.websocket_connect(f"/ws/{token}") as ws:
            trainer = Trainer(ws)
            trainer.through_practice()
            trainer.train(max_steps=8)
        live = services(first).sessions.sessions[participant_id(first, token)].run
        assert live is not None and isinstance(live.engine, LearnerEngine)
        learned = live.engine.learner.model.to_dict()
        steps_done = live.engine.steps
    with TestClient(create_app(settings)) as second:
        with second.websocket_connect(f"/ws/{token}") as ws:
            hello = Trainer(ws).until("hello")
            assert hello["phase"] == "training" and hello["last_step"]["step"] == steps_done - 1
        rebuilt = services(second).sessions.sessions[participant_id(second, token)].run
        assert rebuilt is not None and isinstance(rebuilt.engine, LearnerEngine)
        assert rebuilt.engine.learner.model.to_dict() == learned
        assert rebuilt.engine.steps == steps_done


def participant_id(client: TestClient, token: str) -> int:
    with services(client).db.session() as db:
        return participant(db, token).id


def test_a_finished_run_replays_to_its_logged_snapshot(client: TestClient) -> None:
    token = start(client, max_steps=25)
    with client.websocket_connect(f"/ws/{token}") as ws:
        trainer = Trainer(ws)
        trainer.through_practice()
        trainer.train(press_every=3, value=-1)
    with services(client).db.session() as db:
        run = db.scalar(select(Run).where(Run.phase == "training"))
        assert run is not None and run.final_snapshot is not None
        opened = rebuild(db, run)
        engine = opened.engine
        assert isinstance(engine, LearnerEngine)
        engine.end(run.end_participant_time)
        snapshot = engine.learner.snapshot()
        assert snapshot["weights"] == run.final_snapshot["weights"]
        assert snapshot["planner"] == run.final_snapshot["planner"]
        assert RunSpec.from_dict(run.run_spec).stop.max_steps == 25


def test_abandoned_session_ends_the_run_and_releases_the_slot(database_url: str) -> None:
    with TestClient(create_app(make_settings(database_url, abandon_after_s=0.3))) as client:
        token = start(client, max_steps=100)
        with client.websocket_connect(f"/ws/{token}") as ws:
            trainer = Trainer(ws)
            trainer.through_practice()
            trainer.train(max_steps=2)
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline:
            with services(client).db.session() as db:
                if participant(db, token).stage == "abandoned":
                    break
            time.sleep(0.05)
        with services(client).db.session() as db:
            assert participant(db, token).stage == "abandoned"
            run = db.scalar(select(Run).where(Run.phase == "training"))
            assert run is not None and run.end_reason == "abandoned"
            assignment = db.scalar(select(Assignment))
            assert assignment is not None and assignment.released_at is not None
        page = client.get(f"/p/{token}").text
        assert "away for too long" in page


def test_a_second_tab_replaces_the_first(client: TestClient) -> None:
    token = start(client)
    with client.websocket_connect(f"/ws/{token}") as first:
        Trainer(first).until("hello")
        with client.websocket_connect(f"/ws/{token}") as second:
            assert Trainer(second).until("hello")["phase"] == "control"
            assert Trainer(first).until("error")["code"] == "replaced"
            second.send_json({"type": "ready"})
            second.send_json({"type": "move", "action": "left"})
            assert Trainer(second).until("step")["cell"] == [3, 0]


def test_unknown_token_and_finished_participant_sockets(client: TestClient) -> None:
    with client.websocket_connect("/ws/nobody") as ws:
        assert ws.receive_json()["code"] == "unknown-participant"
    create_short_experiment(client)
    token = enter(client, "short", PROLIFIC_PID="early")
    with client.websocket_connect(f"/ws/{token}") as ws:
        assert ws.receive_json() == {
            "v": PROTOCOL_VERSION,
            "type": "redirect",
            "url": f"/p/{token}",
        }


def test_late_reports_of_the_previous_phase_land_in_its_own_run(client: TestClient) -> None:
    token = start(client, max_steps=30)
    with client.websocket_connect(f"/ws/{token}") as ws:
        trainer = Trainer(ws)
        trainer.drive_control()
        hello = trainer.until("hello")
        ws.send_json({"type": "ready"})
        steps = [trainer.until("step") for _ in range(4)]  # practice: 4 steps, then run_end
        trainer.until("run_end")
        assert trainer.until("hello")["phase"] == "training"
        late = steps[-1]
        ws.send_json({"type": "shown", "step": late["step"], "t": 9.0, "phase": "practice"})
        press = {
            "type": "press",
            "seq": 77,
            "value": -1,
            "key": "z",
            "t": 9.5,
            "step": late["step"],
        }
        ws.send_json({**press, "phase": "practice"})
        # both acknowledged, the report's on the press's ack or on its own (after 1.5 steps)
        while 77 not in trainer.inbox.acked or (
            ("practice", late["step"]) not in trainer.inbox.shown_acked
        ):
            trainer.receive()
        assert hello["phase"] == "practice"
    with services(client).db.session() as db:
        practice = db.scalar(select(Run).where(Run.phase == "practice"))
        assert practice is not None
        step = db.scalar(select(Step).where(Step.run_id == practice.id, Step.index == late["step"]))
        assert step is not None and step.shown_time == 9.0
        kept = db.scalar(select(Press).where(Press.seq == 77))
        assert (
            kept is not None and kept.run_id == practice.id and kept.ordinal is None
        )  # not credited


def test_a_control_period_whose_last_move_was_stored_before_a_crash_goes_on_to_practice(
    sqlite_url: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The kill fell between the control period's last move (committed) and the phase
    change (not): the next process begins practice when the page is ready again. (On
    SQLite only: the crash stands in for a dead process, whose PostgreSQL connection the
    test cannot close the way the server's death does.)"""
    settings = make_settings(sqlite_url)
    crashed = []

    async def crash(self: object, reason: str, end_time: float | None) -> None:
        crashed.append(reason)
        raise RuntimeError("the process died here")

    with TestClient(create_app(settings)) as first:
        token = start(first)
        monkeypatch.setattr(LiveParticipant, "finish_phase", crash)
        with first.websocket_connect(f"/ws/{token}") as ws:
            trainer = Trainer(ws)
            hello = trainer.until("hello")
            ws.send_json({"type": "ready"})
            task = task_shown(hello["map"])
            best = optimal_actions(task)
            position, goals = tuple(hello["position"]), 0
            while goals < 2:
                ws.send_json({"type": "move", "action": ACTIONS[best[task.state_of(position)][0]]})
                step = trainer.until("step")
                goals += step["goal"]
                position = tuple(hello["map"]["start"] if step["goal"] else step["cell"])
            assert trainer.until("error")["code"] == "server"
        monkeypatch.undo()
    assert crashed == ["goals"]
    second = TestClient(create_app(settings))  # the next process, on the same database
    with second, second.websocket_connect(f"/ws/{token}") as ws:
        trainer = Trainer(ws)
        assert trainer.until("hello")["phase"] == "control"
        ws.send_json({"type": "ready"})
        assert trainer.until("run_end")["phase"] == "control"
        assert trainer.until("hello")["phase"] == "practice"
    with services(second).db.session() as db:
        assert participant(db, token).stage == "practice"
