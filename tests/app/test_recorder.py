"""The recorder: group commits, rows ahead of ops, the ops' time budget, failures isolated."""

from __future__ import annotations

import asyncio
import time
from typing import Any

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import bindparam, delete, func, select
from sqlalchemy.orm import Session

from agent.engine import StepTaken
from app.flow import event_rows
from app.live.recorder import Recorder, Rows
from app.live.runs import shown_rows, step_rows
from app.main import create_app
from kermitbot.study.database import Database
from kermitbot.study.models import Run, SessionEvent, Step
from tests.app.settings_for_tests import make_settings

from .factories import create_short_experiment, enter, participant


def a_run(database_url: str) -> tuple[int, int]:
    """A participant and an (empty) run of theirs; returns (participant id, run id)."""
    with TestClient(create_app(make_settings(database_url))) as client:
        create_short_experiment(client)
        token = enter(client, "short", PROLIFIC_PID="recorded")
    db = Database(database_url)
    with db.transaction() as session:
        pid = participant(session, token).id
        run = Run(participant_id=pid, phase="training", seed=1, run_spec={})
        session.add(run)
        session.flush()
        run_id = run.id
    db.dispose()
    return pid, run_id


def step(index: int) -> StepTaken:
    return StepTaken(
        step=index, episode=0, cell=(0, 0), action=1, next_cell=(0, 1), goal=False, pit=False,
        goals=0, steps_left=10, td_updates=40, participant_now=None, finished=(), end_reason=None,
    )  # fmt: skip


def event_op(pid: int, kind: str, pause_s: float = 0.0) -> Any:
    def op(session: Session) -> str:
        time.sleep(pause_s)  # an op as slow as opening a run
        session.add(SessionEvent(participant_id=pid, kind=kind, server_time=0.0, detail={}))
        return kind

    return op


def failing_op(session: Session) -> None:
    raise ValueError("this op is broken")


async def record(database_url: str, work: Any) -> Any:
    db = Database(database_url)
    recorder = Recorder(db, group_window_s=0.002)
    await recorder.start()
    try:
        return await work(recorder), recorder
    finally:
        await recorder.stop()
        db.dispose()


def test_many_writers_share_few_commits_and_every_entry_lands(database_url: str) -> None:
    pid, run_id = a_run(database_url)

    async def work(recorder: Recorder) -> list[Any]:
        steps = [recorder.write_rows(*step_rows(run_id, step(i), ordinal=i)) for i in range(200)]
        events = [recorder.write(event_op(pid, f"e{i}")) for i in range(20)]
        return await asyncio.gather(*steps, *events)

    results, recorder = asyncio.run(record(database_url, work))
    assert results[200:] == [f"e{i}" for i in range(20)]  # each op's own result comes back
    assert recorder.commits < 220 / 4
    db = Database(database_url)
    with db.session() as session:
        indexes = session.scalars(select(Step.index).where(Step.run_id == run_id)).all()
        assert sorted(indexes) == list(range(200))
        events = session.scalar(select(func.count()).select_from(SessionEvent))
        assert events is not None and events >= 20
    db.dispose()


def test_an_update_finds_the_row_inserted_in_the_same_group(database_url: str) -> None:
    _, run_id = a_run(database_url)

    async def work(recorder: Recorder) -> None:
        # the update is queued first, as a late report can be: inserts still go first
        update = recorder.write_rows(*shown_rows(run_id, 0, time_shown=12.5, ordinal=1))
        insert = recorder.write_rows(*step_rows(run_id, step(0), ordinal=0))
        await asyncio.gather(insert, update)

    asyncio.run(record(database_url, work))
    db = Database(database_url)
    with db.session() as session:
        assert session.scalars(select(Step.shown_time)).all() == [12.5]
    db.dispose()


def test_rows_never_wait_behind_a_burst_of_slow_ops(database_url: str) -> None:
    pid, run_id = a_run(database_url)

    async def work(recorder: Recorder) -> tuple[int, list[Any]]:
        recorder.op_budget_s = 0.010
        slow = [event_op(pid, f"s{i}", 0.004) for i in range(40)]
        ops = [asyncio.ensure_future(recorder.write(op)) for op in slow]
        await asyncio.sleep(0.02)  # the burst of ops (≥ 160 ms of work) is under way
        await recorder.write_rows(*step_rows(run_id, step(0), ordinal=0))
        done_before_the_row = sum(op.done() for op in ops)
        return done_before_the_row, await asyncio.gather(*ops)

    (done_before_the_row, results), _ = asyncio.run(record(database_url, work))
    assert results == [f"s{i}" for i in range(40)]  # all ran, each writer got its own, in order
    # the row went in after the cycle in progress (a budget's worth of ops), not the burst
    assert done_before_the_row < 20


def test_a_failing_op_fails_alone(database_url: str) -> None:
    pid, run_id = a_run(database_url)

    async def work(recorder: Recorder) -> list[Any]:
        return await asyncio.gather(  # type: ignore[return-value]
            recorder.write(event_op(pid, "before")),
            recorder.write(failing_op),
            recorder.write(event_op(pid, "after")),
            recorder.write_rows(*step_rows(run_id, step(0), ordinal=0)),
            return_exceptions=True,
        )

    results, _ = asyncio.run(record(database_url, work))
    assert results[0] == "before" and results[2] == "after" and results[3] is None
    assert isinstance(results[1], ValueError)
    db = Database(database_url)
    with db.session() as session:
        kinds = set(session.scalars(select(SessionEvent.kind)).all())
        assert {"before", "after"} <= kinds
        assert session.scalar(select(func.count()).select_from(Step)) == 1
    db.dispose()


def test_a_broken_connection_or_a_bad_row_loses_no_other_row(database_url: str) -> None:
    """The rows lane holds its connection between groups; when that connection breaks (the
    database restarted, say), the group is retried entry by entry and a fresh connection
    takes over; a row the database refuses fails for its own writer only."""
    _, run_id = a_run(database_url)

    async def work(recorder: Recorder) -> tuple[object, object, list[Any]]:
        await recorder.write_rows(*step_rows(run_id, step(0), ordinal=0))
        held = recorder._rows_connection
        assert held is not None
        held.connection.dbapi_connection.close()  # type: ignore[union-attr]
        writes = [recorder.write_rows(*step_rows(run_id, step(i), ordinal=i)) for i in (1, 2)]
        writes.append(recorder.write_rows(*step_rows(run_id + 1000, step(3), ordinal=3)))
        results = await asyncio.gather(*writes, return_exceptions=True)
        await recorder.write_rows(*step_rows(run_id, step(4), ordinal=4))
        return held, recorder._rows_connection, results

    (held, fresh, results), _ = asyncio.run(record(database_url, work))
    assert fresh is not None and fresh is not held
    assert results[:2] == [None, None] and isinstance(results[2], Exception)  # no such run
    db = Database(database_url)
    with db.session() as session:
        assert sorted(session.scalars(select(Step.index)).all()) == [0, 1, 2, 4]
    db.dispose()


@pytest.fixture(autouse=True)
def _quiet_failures(caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level("CRITICAL", logger="app.live.recorder")  # the failing op is logged, on purpose


def test_rows_reach_the_driver_with_every_value_as_given(database_url: str) -> None:
    """The hot path skips SQLAlchemy's per-row processing: ints, floats, bools and None must
    still be stored exactly, and a statement with a single parameter works too."""
    _, run_id = a_run(database_url)
    taken = StepTaken(
        step=0, episode=3, cell=(2, 1), action=3, next_cell=(3, 1), goal=True, pit=False,
        goals=1, steps_left=9, td_updates=4800, participant_now=1_700_000_000.123456,
        finished=(), end_reason=None,
    )  # fmt: skip
    unshown = StepTaken(**{**taken.__dict__, "step": 1, "participant_now": None})

    async def work(recorder: Recorder) -> None:
        await recorder.write_rows(*step_rows(run_id, taken, ordinal=7))
        await recorder.write_rows(*step_rows(run_id, unshown, ordinal=8))
        with_two = select(Step.id).where(Step.run_id == run_id, Step.index == 1)
        db = recorder.db
        with db.session() as session:
            second = session.scalar(with_two)
        one_parameter = delete(Step).where(Step.id == bindparam("b_id"))
        await recorder.write_rows(Rows(one_parameter, [{"b_id": second}]))

    asyncio.run(record(database_url, work))
    db = Database(database_url)
    with db.session() as session:
        (kept,) = session.scalars(select(Step).where(Step.run_id == run_id)).all()
        assert (kept.index, kept.episode, kept.x, kept.y, kept.action) == (0, 3, 2, 1, 3)
        assert (kept.next_x, kept.next_y, kept.td_updates, kept.ordinal) == (3, 1, 4800, 7)
        assert kept.goal is True and kept.pit is False
        assert kept.participant_now == 1_700_000_000.123456
        assert kept.shown_time is None and kept.shown_ordinal is None
    db.dispose()


def test_an_event_through_the_hot_path_is_stored_as_the_orm_would_store_it(
    database_url: str,
) -> None:
    """Connection events skip the ORM: their JSON detail (serialised before the driver sees
    it) must read back equal to the same detail written through the ORM, hostile text too."""
    pid, run_id = a_run(database_url)
    detail = {
        "raw": 'he said "hi"\\ \u00e9\u6f22 \U0001f916 \x01 \u2028 </script>',
        "code": "bad-json",
        "nested": {"n": [1, 2.5, None, True]},
    }

    async def work(recorder: Recorder) -> None:
        rows = event_rows(
            pid, "protocol-error", run_id=run_id, participant_time=12.5, detail=detail
        )
        await recorder.write_rows(*rows)
        await recorder.write_rows(*event_rows(pid, "connect"))

        def through_the_orm(session: Session) -> None:
            session.add(
                SessionEvent(
                    participant_id=pid, kind="orm", server_time=0.0, detail=detail, run_id=run_id
                )
            )

        await recorder.write(through_the_orm)

    began = time.time()
    asyncio.run(record(database_url, work))
    db = Database(database_url)
    with db.session() as session:
        events = {
            e.kind: e
            for e in session.scalars(select(SessionEvent).where(SessionEvent.participant_id == pid))
        }
        error, connect, orm = events["protocol-error"], events["connect"], events["orm"]
        assert error.detail == orm.detail == detail
        assert (error.run_id, error.participant_time) == (run_id, 12.5)
        assert began <= error.server_time <= connect.server_time <= time.time()
        assert connect.detail == {} and connect.run_id is None and connect.participant_time is None
    db.dispose()
