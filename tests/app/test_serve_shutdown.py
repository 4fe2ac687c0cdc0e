"""``kermitbot serve`` stops on SIGTERM while admins have live views open, of a participant
who is not live: one tab closed before, one still open (uvicorn waits for every handler, so a
watch that never noticed its closed tab kept the server from stopping)."""

from __future__ import annotations

import signal
import subprocess
from pathlib import Path

import httpx
from sqlalchemy import select
from websockets.sync.client import connect

from app.main import prepare_database
from app.settings import Settings
from kermitbot.harness.live_server import free_port, output_of, start_server, wait_for_port
from kermitbot.study.database import Database
from kermitbot.study.models import Participant

PASSWORD = "shutdown test password"


def test_serve_stops_with_live_views_of_a_participant_who_is_not_live(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'shutdown.db'}"
    prepare_database(Settings(database_url=url, admin_password=PASSWORD)).dispose()
    port = free_port()
    process = start_server(url, port)
    try:
        wait_for_port(process, port)
        base = f"http://127.0.0.1:{port}"
        with httpx.Client(base_url=base) as http:
            entered = http.get("/study/demo", params={"PROLIFIC_PID": "w1", "STUDY_ID": "s"})
            assert entered.status_code == 303
            login = {"username": "admin", "password": PASSWORD}
            assert http.post("/admin/login", data=login).status_code == 303  # to /admin
            cookie = "; ".join(f"{k}={v}" for k, v in http.cookies.items())
        db = Database(url)
        with db.session() as session:
            participant = session.scalar(select(Participant))
            assert participant is not None and participant.stage == "consent"
            participant_id = participant.id
        db.dispose()
        headers = {"Cookie": cookie, "Origin": base}
        watch = f"ws://127.0.0.1:{port}/admin/ws/watch/{participant_id}"
        with connect(watch, additional_headers=headers, open_timeout=10) as open_tab:
            with connect(watch, additional_headers=headers, open_timeout=10) as closed_tab:
                for tab in (closed_tab, open_tab):
                    assert '"idle"' in str(tab.recv(timeout=10))
            process.terminate()
            try:
                process.wait(timeout=20)
            except subprocess.TimeoutExpired:
                raise AssertionError(f"serve did not stop:\n{output_of(process)}") from None
        # uvicorn shuts down, then re-raises the signal it caught: the status says SIGTERM
        assert process.returncode in (0, -signal.SIGTERM), output_of(process)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
