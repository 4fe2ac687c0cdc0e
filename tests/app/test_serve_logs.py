"""``kermitbot serve`` with ``KERMITBOT_LOG_FORMAT=json``: every line it logs, the app's and
uvicorn's, is one JSON object."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from websockets.exceptions import InvalidStatus
from websockets.sync.client import connect
from websockets.typing import Origin

from kermitbot.harness.live_server import (
    free_port,
    start_server,
    stop_server,
    wait_for_port,
)


def test_json_logs_are_one_object_a_line(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'logs.db'}"
    port = free_port()
    process = start_server(url, port, log_format="json")
    try:
        wait_for_port(process, port)
        # a page of another site: refused, and the app logs a warning saying so
        with pytest.raises(InvalidStatus):
            connect(f"ws://127.0.0.1:{port}/ws/anyone", origin=Origin("https://elsewhere.example"))
    finally:
        printed = stop_server(process)
    lines = [line for line in printed.splitlines() if line.strip()]
    entries = [json.loads(line) for line in lines]  # fails on any line that is not JSON
    refused = [e for e in entries if e["logger"] == "app.live.socket"]
    assert refused and refused[0]["level"] == "WARNING"
    assert "origin https://elsewhere.example" in refused[0]["message"]
    # what the command says at start, where the study is, comes as JSON too
    said = [e["message"] for e in entries if e["logger"] == "kermitbot.serve"]
    assert said[0] == f"Kermitbot study server on http://127.0.0.1:{port}"
