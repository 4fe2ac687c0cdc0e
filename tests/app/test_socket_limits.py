"""The websockets' limits at the server: where a page may come from, how large a frame may
be before it is read whole."""

from __future__ import annotations

import asyncio

import httpx
import pytest
import websockets
from fastapi.testclient import TestClient
from starlette.websockets import WebSocketDisconnect

from app.live.protocol import CloseCode
from app.main import create_app, prepare_database
from app.settings import Settings
from kermitbot.harness.live_server import live_server
from tests.app.settings_for_tests import make_settings

from .factories import create_short_experiment, enter, log_in, to_control


def participant_in_control(client: TestClient) -> str:
    create_short_experiment(client)
    token = enter(client, "short", PROLIFIC_PID="limits")
    to_control(client, token)
    return token


def refused_with(client: TestClient, path: str, origin: str) -> int | None:
    try:
        with client.websocket_connect(path, headers={"origin": origin}) as ws:
            ws.receive_json()
    except WebSocketDisconnect as closed:
        return closed.code
    return None


def test_a_page_of_another_site_may_not_open_a_socket(client: TestClient) -> None:
    token = participant_in_control(client)
    evil = "https://evil.example"
    assert refused_with(client, f"/ws/{token}", evil) == CloseCode.FORBIDDEN_ORIGIN
    log_in(client)
    assert refused_with(client, "/admin/ws/watch/1", evil) == CloseCode.FORBIDDEN_ORIGIN
    # this server's own pages (the host they asked for), and clients without an Origin
    with client.websocket_connect(f"/ws/{token}", headers={"origin": "http://testserver"}) as ws:
        assert ws.receive_json()["type"] == "hello"
    with client.websocket_connect(f"/ws/{token}") as ws:
        assert ws.receive_json()["type"] == "hello"


def test_listed_origins_may_open_a_socket(sqlite_url: str) -> None:
    settings = make_settings(sqlite_url, allowed_origins=["https://study.example.org"])
    with TestClient(create_app(settings)) as client:
        token = participant_in_control(client)
        origin = {"origin": "https://study.example.org"}
        with client.websocket_connect(f"/ws/{token}", headers=origin) as ws:
            assert ws.receive_json()["type"] == "hello"
        assert refused_with(client, f"/ws/{token}", "https://other.example.org") == 4403


@pytest.mark.slow
def test_a_huge_frame_closes_its_connection_unread(sqlite_url: str) -> None:
    prepare_database(Settings(database_url=sqlite_url))
    with live_server(sqlite_url) as base:
        with httpx.Client(base_url=base, follow_redirects=False) as http:
            entered = http.get("/study/demo", params={"PROLIFIC_PID": "big"})
            token = entered.headers["location"].rsplit("/", 1)[-1]
            http.post(f"/p/{token}/consent", data={"agree": "yes"})
            http.post(f"/p/{token}/instructions")
        url = base.replace("http", "ws") + f"/ws/{token}"

        async def scenario() -> tuple[int | None, str, str]:
            async with websockets.connect(url, max_size=2**20) as ws:
                await ws.recv()  # hello
                with pytest.raises(websockets.ConnectionClosed) as closed:
                    await ws.send("x" * (16 * 2**20))  # 16 MiB: refused as it is read
                    while True:
                        await asyncio.wait_for(ws.recv(), 10)
                code = closed.value.rcvd.code if closed.value.rcvd else None
            async with websockets.connect(url) as ws:  # the participant carries on
                hello = await ws.recv()
                await ws.send('{"type": "ready"' + " " * 5000 + "}")  # over 4 KiB, under 64
                reply = await asyncio.wait_for(ws.recv(), 10)
            return code, str(hello), str(reply)

        code, hello, reply = asyncio.run(scenario())
        assert code == 1009  # message too big
        assert '"hello"' in hello and '"too-large"' in reply
