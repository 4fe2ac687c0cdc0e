"""``kermitbot backup`` while the server runs: a backup taken mid-study restores into a
database whose analysis equals the live database's at that moment, and a backup taken while
steps are being committed is one consistent snapshot."""

from __future__ import annotations

import json
import shutil
import sqlite3
import threading
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from analysis.data import load_from_db
from app.main import create_app
from kermitbot.cli.analysis import main as analysis_main
from kermitbot.cli.main import main
from kermitbot.study.backup import pg_dump_command
from tests.app.factories import services
from tests.app.live_helpers import start, wait_for_event
from tests.app.settings_for_tests import make_settings
from tests.app.ws_driver import Trainer

APPEND_ONLY = ("steps", "presses", "credits", "session_events")
"""Tables whose rows, once committed, change only in ``LATER``: a snapshot holds a prefix of
each."""
LATER = {"shown_time", "shown_server_time", "shown_ordinal"}
"""A step's columns filled in when the page reports it shown."""


def written_at_insert(db: sqlite3.Connection, table: str) -> str:
    columns = [r[1] for r in db.execute(f"PRAGMA table_info({table})")]
    return ", ".join(f'"{c}"' for c in columns if c not in LATER)


def report(url: str, out: Path) -> str:
    argv = ["report", "--db", url, "--experiment", "short", "--out", str(out), "--quiet"]
    assert analysis_main([*argv, "--no-heat-maps"]) == 0
    return (out / "results.json").read_text()


def restored(backup: Path, folder: Path) -> str:
    """The backup put where a database goes (as a restore does), as a database URL."""
    target = folder / "restored.db"
    shutil.copyfile(backup, target)
    return f"sqlite:///{target}"


def test_a_backup_mid_study_restores_to_the_live_databases_analysis(
    sqlite_url: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    with TestClient(create_app(make_settings(sqlite_url))) as client:
        token = start(client, max_steps=40)
        with client.websocket_connect(f"/ws/{token}") as ws:
            trainer = Trainer(ws)
            trainer.through_practice()
            trainer.train(max_steps=6)  # mid-training: its run is open
            ws.send_json({"type": "visibility", "hidden": True, "t": 50.0})
            wait_for_event(client, "pause")  # the page is away: the study writes nothing now
            out = tmp_path / "backup.db"
            assert main(["backup", str(out), "--db", sqlite_url]) == 0
            assert capsys.readouterr().out.strip() == str(out)
            live = load_from_db(sqlite_url, "short").rows
            live_report = report(sqlite_url, tmp_path / "live")
            ws.send_json({"type": "visibility", "hidden": False, "t": 51.0})
            trainer.until("step")  # and the study goes on
        url = restored(out, tmp_path)
        assert load_from_db(url, "short").rows == live
        assert len(live["steps"]) >= 6 and live["presses"]
        assert report(url, tmp_path / "restored") == live_report
        assert json.loads(live_report)["conditions"]
        assert services(client).db.url == sqlite_url


def test_a_backup_while_steps_are_committed_is_one_consistent_snapshot(
    sqlite_url: str, tmp_path: Path
) -> None:
    settings = make_settings(sqlite_url)
    out = tmp_path / "backup.db"
    with TestClient(create_app(settings)) as client:
        token = start(client, max_steps=1000)  # 10 s of steps: the backup lands mid-run
        with client.websocket_connect(f"/ws/{token}") as ws:
            trainer = Trainer(ws)
            trainer.through_practice()
            trainer.train(max_steps=100)
            backing_up = threading.Thread(
                target=main, args=(["backup", str(out), "--db", sqlite_url],)
            )
            backing_up.start()  # while the steps go on being committed
            assert trainer.answer()["type"] == "run_end"
            backing_up.join(30)
        assert out.is_file()
    backup = sqlite3.connect(out)
    live = sqlite3.connect(sqlite_url.removeprefix("sqlite:///"))
    try:
        assert backup.execute("PRAGMA integrity_check").fetchone() == ("ok",)
        taken = {t: backup.execute(f"SELECT count(*) FROM {t}").fetchone()[0] for t in APPEND_ONLY}
        for table in APPEND_ONLY:
            columns = written_at_insert(live, table)
            rows = backup.execute(f"SELECT {columns} FROM {table} ORDER BY id").fetchall()
            newest = max((r[0] for r in rows), default=0)
            before = live.execute(
                f"SELECT {columns} FROM {table} WHERE id <= ? ORDER BY id", (newest,)
            ).fetchall()
            assert rows == before, table  # every row committed before it, and no other
        total = live.execute("SELECT count(*) FROM steps").fetchone()[0]
        assert 0 < taken["steps"] < total  # taken while the run went on
        newest = backup.execute('SELECT "index" FROM steps ORDER BY id DESC LIMIT 1').fetchone()
        assert newest[0] >= 99  # the 100th training step was committed before it was sent
    finally:
        backup.close()
        live.close()


def test_a_backup_never_overwrites_and_postgres_is_pointed_to_pg_dump(
    sqlite_url: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "backup.db"
    out.write_text("an earlier backup")
    main(["experiment", "create", "one", "--preset", "local-bias", "--db", sqlite_url])
    assert main(["backup", str(out), "--db", sqlite_url]) == 2
    assert "exists already" in capsys.readouterr().err
    assert out.read_text() == "an earlier backup"
    pg = "postgresql+psycopg://kermit:secret@db.example.org:5432/study"
    assert main(["backup", str(tmp_path / "pg.dump"), "--db", pg]) == 2
    said = capsys.readouterr().err
    assert pg_dump_command(pg, tmp_path / "pg.dump") in said
    assert "'postgresql://kermit@db.example.org:5432/study'" in said
    assert "secret" not in said  # a password is never printed
