"""The replay API: a frame for every stored step, only for practice and training runs, only
for a logged-in admin."""

from __future__ import annotations

from fastapi.testclient import TestClient
from sqlalchemy import select

from app.main import create_app
from kermitbot.simulation.study import simulate_experiment
from kermitbot.study.database import Database, upgrade_schema
from kermitbot.study.models import Credit, Press, Run, SessionEvent, Step

from .factories import log_in
from .settings_for_tests import make_settings


def simulated_training(database_url: str) -> Database:
    """A database with one simulated participant's training run (failure-state, crowd)."""
    upgrade_schema(database_url)
    db = Database(database_url)
    simulate_experiment(db, "failure-state", 1, "crowd", 6, slug="r", progress=False)
    return db


def test_the_replay_has_every_step_press_and_credit_of_the_run(database_url: str) -> None:
    db = simulated_training(database_url)
    with db.session() as session:
        run = session.scalars(select(Run).where(Run.phase == "training")).first()
        assert run is not None
        steps = session.scalars(select(Step).where(Step.run_id == run.id)).all()
        presses = session.scalars(select(Press).where(Press.run_id == run.id)).all()
        credits = session.scalars(select(Credit).where(Credit.run_id == run.id)).all()
        run_id = run.id
    db.dispose()
    with TestClient(create_app(make_settings(database_url))) as client:
        assert client.get(f"/admin/api/runs/{run_id}/replay").status_code in (303, 401)
        log_in(client)
        data = client.get(f"/admin/api/runs/{run_id}/replay").json()
        assert client.get("/admin/api/runs/999999/replay").status_code == 404
    assert [f["step"] for f in data["frames"]] == [s["step"] for s in data["steps"]]
    assert len(data["steps"]) == len(steps) and data["map"]["pit"] is not None
    assert {(s.index, s.next_x, s.next_y) for s in steps} == {
        (s["step"], *s["cell"]) for s in data["steps"]
    }
    assert {p.seq for p in presses} == {p["seq"] for p in data["presses"]}
    shares = {(int(seq), int(step)) for step, cs in data["credits"].items() for seq, _ in cs}
    assert shares == {(c.press_seq, c.step_index) for c in credits}
    assert all(len(f["values"]) == len(data["cells"]) == 30 for f in data["frames"])


def test_the_replay_says_where_the_page_lost_keyboard_focus(database_url: str) -> None:
    db = simulated_training(database_url)
    with db.transaction() as session:
        run = session.scalars(select(Run).where(Run.phase == "training")).first()
        assert run is not None
        shown = {
            s.index: s.shown_time
            for s in session.scalars(select(Step).where(Step.run_id == run.id))
            if s.shown_time is not None
        }
        lost, back, again = shown[3] + 0.1, shown[3] + 2.6, shown[7] + 0.05
        for kind, t, order in [
            ("focus-lost", lost, 1),
            ("focus-back", back, 2),
            ("focus-lost", again, 3),
        ]:
            session.add(
                SessionEvent(
                    participant_id=run.participant_id,
                    run_id=run.id,
                    kind=kind,
                    server_time=float(order),
                    participant_time=t,
                    detail={},
                )
            )
        run_id = run.id
    db.dispose()
    with TestClient(create_app(make_settings(database_url))) as client:
        log_in(client)
        data = client.get(f"/admin/api/runs/{run_id}/replay").json()
    assert data["focus"] == [
        {"step": 3, "lost": lost, "back": back},
        {"step": 7, "lost": again, "back": None},
    ]
