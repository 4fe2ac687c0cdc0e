"""The page's outbox in Chromium: after an outage its backlog is sent again paced, never in
one burst into the server's rate limit, and a report left unacknowledged is sent again
without waiting for a reconnection. The page's own module, against a stand-in socket."""

from __future__ import annotations

import itertools
import json
from collections.abc import Iterator
from pathlib import Path

import pytest

from app.live.protocol import RESEND_AFTER_S, RESEND_PER_S, page_constants
from app.main import prepare_database
from app.settings import Settings
from kermitbot.harness.live_server import live_server

pytestmark = pytest.mark.browser

CHROMIUM = "/usr/bin/chromium"

FAKE_SOCKET = """
window.sent = [];
class FakeSocket {
  constructor(url) {
    this.readyState = 0; this.listeners = {}; window.socket = this;
    setTimeout(() => { this.readyState = 1; this.emit("open", {}); }, 0);
  }
  addEventListener(type, f) { (this.listeners[type] ||= []).push(f); }
  emit(type, event) { (this.listeners[type] || []).forEach((f) => f(event)); }
  send(text) { window.sent.push([performance.now(), JSON.parse(text)]); }
  close() {}
}
FakeSocket.OPEN = 1;
window.WebSocket = FakeSocket;
"""

PAGE = """<!doctype html><html><body>
<script type="application/json" id="protocol">{protocol}</script>
<script type="module">
import {{ Connection }} from "/static/js/connection.js";
window.connection = new Connection("/ws/none", {{ onMessage() {{}}, onState() {{}} }});
</script></body></html>"""


@pytest.fixture
def page_url(tmp_path: Path) -> Iterator[str]:
    url = f"sqlite:///{tmp_path / 'outbox.db'}"
    prepare_database(Settings(database_url=url)).dispose()
    with live_server(url) as base:
        yield base


def test_the_outbox_is_sent_again_paced(page_url: str) -> None:
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser = p.chromium.launch(
            executable_path=CHROMIUM,
            args=["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking"],
        )
        page = browser.new_page()
        page.add_init_script(FAKE_SOCKET)
        html = PAGE.format(protocol=json.dumps(page_constants()))
        page.route(
            f"{page_url}/outbox", lambda route: route.fulfill(body=html, content_type="text/html")
        )
        page.goto(f"{page_url}/outbox")
        page.wait_for_function("window.socket && window.socket.readyState === 1")
        # an outage: 40 presses kept in the outbox, none sent
        page.evaluate(
            """() => {
              window.socket.readyState = 3;
              for (let seq = 1; seq <= 40; seq++)
                window.connection.sendReliably(`press:${seq}`, {type: "press", seq});
            }"""
        )
        assert page.evaluate("window.sent.length") == 0
        # back: a new socket, and the page asks for its outbox to be sent again (on hello)
        page.evaluate("() => { window.connection.open(); }")
        page.wait_for_function("window.socket.readyState === 1")
        page.evaluate(
            """() => {
              window.connection.resendOutbox();
              // the server acknowledges presses 11-20 before their turn: not sent again
              for (let seq = 11; seq <= 20; seq++)
                window.socket.emit("message", {data: JSON.stringify({type: "ack", seq})});
            }"""
        )
        page.wait_for_timeout(2500)
        sent = page.evaluate("window.sent")
        # in order, each once, the acknowledged ones skipped, one every 1/RESEND_PER_S s
        assert [m["seq"] for _, m in sent] == [*range(1, 11), *range(21, 41)]
        times = [t for t, _ in sent]
        gaps = [b - a for a, b in itertools.pairwise(times)]
        assert min(gaps) >= 1000 / RESEND_PER_S - 5  # paced, never a burst
        # one report never acknowledged is sent again after RESEND_AFTER_S, unprompted
        page.evaluate(
            """() => {
              window.sent = [];
              for (let seq = 1; seq <= 40; seq++)
                window.socket.emit("message", {data: JSON.stringify({type: "ack", seq})});
              window.connection.sendReliably("press:99", {type: "press", seq: 99});
            }"""
        )
        page.wait_for_timeout(1000 * RESEND_AFTER_S * 1.6 + 500)
        again = [m["seq"] for _, m in page.evaluate("window.sent")]
        assert again.count(99) >= 2 and set(again) == {99}
        browser.close()
