"""The experimenter's admin: access control, experiments, links, monitor, data, audit."""

from __future__ import annotations

import io
import json
import re
import time
import zipfile
from collections.abc import Iterator
from typing import Any

import pytest
from fastapi.routing import APIRoute, APIWebSocketRoute
from fastapi.testclient import TestClient
from sqlalchemy import func, select
from starlette.websockets import WebSocketDisconnect

from agent.presets import get_preset
from kermitbot.study.models import (
    AuditEntry,
    Condition,
    Experiment,
    Participant,
    Press,
    Run,
    Step,
)

from .factories import create_short_experiment, enter, log_in, participant, services, to_control
from .ws_driver import Trainer

PUBLIC_ADMIN_ROUTES = {("/admin/login", "GET"), ("/admin/login", "POST")}


def all_routes(routes: list[Any], prefix: str = "") -> Iterator[tuple[str, Any]]:
    """Every route of the app, looking inside included routers."""
    for route in routes:
        inner = getattr(route, "original_router", None)
        if inner is not None:
            yield from all_routes(inner.routes, prefix + (route.include_context.prefix or ""))
        else:
            yield prefix + getattr(route, "path", ""), route


def admin_routes(client: TestClient) -> list[tuple[str, str]]:
    routes = []
    for path, route in all_routes(client.app.routes):  # type: ignore[attr-defined]
        if isinstance(route, APIRoute) and path.startswith("/admin"):
            routes += [(path, method) for method in route.methods or ()]
    return routes


def concrete(path: str) -> str:
    return re.sub(r"\{[^}]+\}", "1", path)


def test_every_admin_route_refuses_anonymous_and_participant_requests(client: TestClient) -> None:
    create_short_experiment(client)
    token = enter(client, "short", PROLIFIC_PID="someone")
    routes = admin_routes(client)
    assert len(routes) >= 15
    for path, method in routes:
        if (path, method) in PUBLIC_ADMIN_ROUTES:
            continue
        url = concrete(path)
        for cookies in ({}, {"kb_admin": "forged.value.sig", f"kb_{1}": token}):
            client.cookies.clear()
            for k, v in cookies.items():
                client.cookies.set(k, v)
            response = client.request(
                method, url, headers={"accept": "text/html"}, follow_redirects=False
            )
            assert response.status_code in (303, 401), (method, url, response.status_code)
            if response.status_code == 303:
                assert response.headers["location"].startswith("/admin/login")
            api = client.request(
                method, url, headers={"accept": "application/json"}, follow_redirects=False
            )
            assert api.status_code == 401, (method, url)
    watch = [
        p
        for p, r in all_routes(client.app.routes)  # type: ignore[attr-defined]
        if isinstance(r, APIWebSocketRoute) and p.startswith("/admin")
    ]
    assert watch
    client.cookies.clear()
    with client.websocket_connect("/admin/ws/watch/1") as ws:
        assert ws.receive_json()["code"] == "not-logged-in"
        with pytest.raises(WebSocketDisconnect):
            ws.receive_json()


def test_login_logout_and_wrong_passwords(client: TestClient) -> None:
    assert (
        client.post("/admin/login", data={"username": "admin", "password": "nope"}).status_code
        == 401
    )
    csrf = log_in(client)
    assert client.get("/admin", headers={"accept": "text/html"}).status_code == 200
    assert (
        client.post("/admin/logout", data={"csrf": csrf}, follow_redirects=False).status_code == 303
    )
    assert (
        client.get("/admin", headers={"accept": "text/html"}, follow_redirects=False).status_code
        == 303
    )
    with services(client).db.session() as db:
        actions = db.scalars(select(AuditEntry.action).order_by(AuditEntry.id)).all()
    assert actions[-3:] == ["login-failed", "login", "logout"]


def test_login_is_rate_limited(client: TestClient) -> None:
    for _ in range(5):
        assert (
            client.post("/admin/login", data={"username": "admin", "password": "x"}).status_code
            == 401
        )
    blocked = client.post(
        "/admin/login", data={"username": "admin", "password": "correct horse battery"}
    )
    assert blocked.status_code == 429


def test_state_changes_need_the_csrf_token(client: TestClient) -> None:
    csrf = log_in(client)
    form = {"preset": "local-bias", "slug": "lb"}
    assert client.post("/admin/experiments", data=form).status_code == 403
    assert client.post("/admin/experiments", data={**form, "csrf": "wrong"}).status_code == 403
    assert client.post("/admin/experiments", data={**form, "csrf": csrf}).status_code == 200
    assert (
        client.post("/admin/experiments/lb/report", headers={"x-csrf-token": "bad"}).status_code
        == 403
    )


def test_create_from_every_preset_exactly_as_specified(client: TestClient) -> None:
    csrf = log_in(client)
    for name in ("episodic-discount", "continuing-task", "local-bias", "failure-state"):
        response = client.post(
            "/admin/experiments", data={"csrf": csrf, "preset": name, "slug": name, "target": "20"}
        )
        assert response.status_code == 200
        with services(client).db.session() as db:
            experiment = db.scalar(select(Experiment).where(Experiment.slug == name))
            assert experiment is not None and experiment.preset == name
            expected = [c.run.to_dict() for c in get_preset(name).conditions]
            assert [c.run_spec for c in experiment.conditions] == expected
            assert {c.target_participants for c in experiment.conditions} == {20}
    duplicate = client.post(
        "/admin/experiments", data={"csrf": csrf, "preset": "local-bias", "slug": "local-bias"}
    )
    assert duplicate.status_code == 400 and "exists already" in duplicate.text
    assert (
        client.post(
            "/admin/experiments", data={"csrf": csrf, "preset": "nope", "slug": "x"}
        ).status_code
        == 400
    )


def test_custom_experiment(client: TestClient) -> None:
    csrf = log_in(client)
    form = {
        "csrf": csrf,
        "slug": "mine",
        "name": "Mine",
        "name_0": "rvi",
        "algorithm_0": "rvi",
        "gamma_0": "1",
        "max_steps_0": "200",
        "max_goals_0": "",
        "target_0": "7",
        "name_1": "avi",
        "algorithm_1": "avi",
        "gamma_1": "0.9",
        "episodic_1": "on",
        "avi_trajectories_per_step_1": "500",
        "ucb_constant_1": "2.5",
        "max_steps_1": "300",
        "max_goals_1": "5",
        "target_1": "8",
    }
    assert client.post("/admin/experiments/custom", data=form).status_code == 200
    with services(client).db.session() as db:
        conditions = db.scalars(
            select(Condition).join(Experiment).where(Experiment.slug == "mine")
        ).all()
        assert [
            (c.name, c.algorithm, c.episodic, c.max_goals, c.target_participants)
            for c in conditions
        ] == [
            ("rvi", "rvi", False, None, 7),
            ("avi", "avi", True, 5, 8),
        ]
        assert conditions[1].run_spec["learner"]["avi_trajectories_per_step"] == 500
        assert conditions[1].run_spec["learner"]["avi_updates_per_step"] is None
        assert conditions[1].run_spec["learner"]["ucb_constant"] == 2.5
    bad = {**form, "slug": "mine2", "pit_1": "on"}  # pit in one condition only
    assert client.post("/admin/experiments/custom", data=bad).status_code == 400
    bad_gamma = {"csrf": csrf, "slug": "mine3", "name_0": "x", "gamma_0": "7"}
    assert client.post("/admin/experiments/custom", data=bad_gamma).status_code == 400


def test_pause_settings_links_and_audit(client: TestClient) -> None:
    csrf = log_in(client)
    client.post("/admin/experiments", data={"csrf": csrf, "preset": "local-bias", "slug": "lb"})
    page = client.get("/admin/experiments/lb").text
    assert (
        "/study/lb?PROLIFIC_PID={{%PROLIFIC_PID%}}&amp;STUDY_ID={{%STUDY_ID%}}&amp;SESSION_ID={{%SESSION_ID%}}"
        in page
    )
    client.post("/admin/experiments/lb/status", data={"csrf": csrf, "status": "paused"})
    assert (
        "not accepting participants" in client.get("/study/lb", params={"PROLIFIC_PID": "new"}).text
    )
    with services(client).db.session() as db:
        first = db.scalars(
            select(Condition).join(Experiment).where(Experiment.slug == "lb")
        ).first()
        assert first is not None
    settings = {
        "csrf": csrf,
        "completion_code": "NEWCODE",
        "completion_url": "https://app.prolific.com/submissions/complete?cc=NEWCODE",
        f"target_{first.id}": "30",
    }
    client.post("/admin/experiments/lb/settings", data=settings)
    with services(client).db.session() as db:
        experiment = db.scalar(select(Experiment).where(Experiment.slug == "lb"))
        assert (
            experiment is not None
            and experiment.status == "paused"
            and experiment.completion_code == "NEWCODE"
        )
        assert experiment.conditions[0].target_participants == 30
        entries = db.scalars(
            select(AuditEntry).where(AuditEntry.experiment_id == experiment.id)
        ).all()
        assert [e.action for e in entries] == [
            "experiment-created",
            "status-changed",
            "settings-changed",
        ]
        assert entries[2].detail["completion_code"] == [
            entries[2].detail["completion_code"][0],
            "NEWCODE",
        ]
    assert (
        client.post(
            "/admin/experiments/lb/status", data={"csrf": csrf, "status": "gone"}
        ).status_code
        == 400
    )


def test_monitor_counts_and_active_sessions(client: TestClient) -> None:
    csrf = log_in(client)
    create_short_experiment(client, max_steps=200)
    token = enter(client, "short", PROLIFIC_PID="watched")
    to_control(client, token)
    with client.websocket_connect(f"/ws/{token}") as ws:
        trainer = Trainer(ws)
        trainer.through_practice()
        trainer.train(max_steps=3)
        ws.send_json({"type": "ping", "id": 1, "t": 1.0, "rtt_ms": 42})
        trainer.until("pong")
        data = client.get("/admin/api/experiments/short/monitor").json()
        active = {c["name"]: c["active"] for c in data["conditions"] if c["active"]}
        assert sum(active.values()) == 1
        (session,) = data["sessions"]
        assert session["phase"] == "training" and session["step"] >= 3 and session["rtt_ms"] == 42
        assert session["run_state"] == "stepping" and session["socket"] == "connected"
        ws.send_json({"type": "visibility", "hidden": True, "t": 2.0})
        ws.send_json({"type": "ping", "id": 2, "t": 2.1})
        trainer.until("pong")
        (session,) = client.get("/admin/api/experiments/short/monitor").json()["sessions"]
        assert session["run_state"] == "paused: page hidden" and session["socket"] == "connected"
    assert csrf


def test_watching_a_session_live(client: TestClient) -> None:
    log_in(client)
    create_short_experiment(client, max_steps=200)
    token = enter(client, "short", PROLIFIC_PID="watched")
    to_control(client, token)
    with client.websocket_connect(f"/ws/{token}") as ws:
        trainer = Trainer(ws)
        trainer.through_practice()
        hello = trainer.until("hello")
        with services(client).db.session() as db:
            pid = participant(db, token).id
        with client.websocket_connect(f"/admin/ws/watch/{pid}") as watch:
            assert watch.receive_json()["type"] == "hello"
            ws.send_json({"type": "ready"})
            step = trainer.until("step")
            ws.send_json(
                {
                    "type": "press",
                    "seq": 500,
                    "value": 1,
                    "key": "/",
                    "t": 2.0,
                    "step": step["step"],
                    "phase": "training",
                }
            )
            seen = [watch.receive_json()]
            while not (seen[-1]["type"] == "press" and seen[-1]["credited"]) and len(seen) < 100:
                seen.append(watch.receive_json())  # (a late report of the practice may come first)
            assert {m["type"] for m in seen} == {"step", "press"}
            press = seen[-1]
            assert press["value"] == 1 and press["credited"] is True
        assert hello["phase"] == "training"


def test_exports_report_and_deleting_a_participant(client: TestClient) -> None:
    csrf = log_in(client)
    create_short_experiment(client, max_steps=8)
    token = enter(client, "short", PROLIFIC_PID="gdpr")
    to_control(client, token)
    with client.websocket_connect(f"/ws/{token}") as ws:
        trainer = Trainer(ws)
        trainer.through_practice()
        trainer.train()
    bundle = zipfile.ZipFile(io.BytesIO(client.get("/admin/experiments/short/export.zip").content))
    names = set(bundle.namelist())
    assert {"short/steps.csv", "short/presses.csv", "short/participants.csv"} <= names
    steps_csv = bundle.read("short/steps.csv").decode().splitlines()
    assert len(steps_csv) == 1 + 38 + 4 + 8  # header + control + practice + training
    data = json.loads(client.get("/admin/experiments/short/export.json").content)
    assert len(data["participants"]) == 1 and len(data["runs"]) == 3
    job = client.post("/admin/experiments/short/report", headers={"x-csrf-token": csrf}).json()
    deadline = time.monotonic() + 60
    while job["state"] in ("queued", "running") and time.monotonic() < deadline:
        time.sleep(0.2)
        job = client.get(f"/admin/api/jobs/{job['id']}").json()
    assert job["state"] == "done", job
    report = zipfile.ZipFile(io.BytesIO(client.get(job["download"]).content))
    assert {"report/report.html", "report/results.json", "report/participants.csv"} <= set(
        report.namelist()
    )
    results = json.loads(report.read("report/results.json"))
    assert sum(c["enrolled"] for c in results["conditions"].values()) == 1

    with services(client).db.session() as db:
        pid = participant(db, token).id
    assert client.post(f"/admin/participants/{pid}/delete", data={"csrf": csrf}).status_code == 200
    with services(client).db.session() as db:
        assert db.get(Participant, pid) is None
        for model in (Run, Step, Press):
            assert db.scalar(select(func.count()).select_from(model)) == 0
        entry = db.scalar(select(AuditEntry).where(AuditEntry.action == "participant-deleted"))
        assert entry is not None and entry.detail == {"participant_id": pid}
        actions = set(db.scalars(select(AuditEntry.action)))
    assert {"exported-csv", "exported-json", "report-requested", "participant-deleted"} <= actions
    assert "participant-deleted" in client.get("/admin/audit").text


def test_worker_ids_are_shown_only_hashed_outside_the_export(client: TestClient) -> None:
    raw = "RAW5f3a9c1e7b2d4WORKER"
    create_short_experiment(client)
    token = enter(client, "short", PROLIFIC_PID=raw, STUDY_ID="s", SESSION_ID="x")
    other = enter(client, "short", PROLIFIC_PID="someone-else")
    to_control(client, token)
    with services(client).db.session() as session:
        found = participant(session, token)
        pid, hashed = found.id, found.worker_hash
    assert hashed and raw not in hashed
    pages = [f"/p/{token}", f"/p/{token}/instructions/1", f"/p/{other}"]
    for url in pages:  # the participant's own pages never echo the id back
        assert raw not in client.get(url).text
    log_in(client)
    admin_pages = [
        "/admin",
        "/admin/experiments/short",
        "/admin/api/experiments/short/monitor",
        "/admin/experiments/short/participants",
        f"/admin/watch/{pid}",
        "/admin/audit",
    ]
    for url in admin_pages:
        response = client.get(url)
        assert response.status_code == 200 and raw not in response.text, url
    listing = client.get("/admin/experiments/short/participants").text
    assert hashed[:12] in listing
    found_page = client.get("/admin/experiments/short/participants", params={"worker": raw}).text
    assert hashed[:12] in found_page and found_page.count("/delete") == 1  # just that one
    export = client.get("/admin/experiments/short/export.zip").content
    with zipfile.ZipFile(io.BytesIO(export)) as exported:
        assert any(raw in exported.read(name).decode() for name in exported.namelist())


def test_watching_a_finished_participant_shows_their_last_step(client: TestClient) -> None:
    """Not live: the last step of their latest run and "finished", not a blank grid."""
    from sqlalchemy import select

    from kermitbot.simulation.study import simulate_experiment
    from kermitbot.study.models import Participant as Row
    from kermitbot.study.models import Run, Step

    log_in(client)
    db = services(client).db
    simulate_experiment(db, "continuing-task", 1, "crowd", 2, slug="sim", progress=False)
    with db.session() as session:
        pid = session.scalars(select(Row.id).where(Row.simulated.is_(True))).first()
        run = session.scalars(select(Run).where(Run.participant_id == pid)).one()
        last = session.scalars(
            select(Step).where(Step.run_id == run.id).order_by(Step.index.desc())
        ).first()
    assert pid is not None and last is not None
    with client.websocket_connect(f"/admin/ws/watch/{pid}") as watch:
        shown = watch.receive_json()
    assert shown["type"] == "ended" and shown["finished"] is True
    assert shown["cell"] == [last.next_x, last.next_y] and shown["step"] == last.index
    assert shown["map"]["width"] == 6 and "finished the study" in shown["message"]
