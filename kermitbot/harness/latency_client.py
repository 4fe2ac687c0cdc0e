"""A scripted participant that keeps its own clock as the task page does, for latency tests.

It joins a study over HTTP, drives the control period, and trains the practice and training
runs over one websocket: every step is "drawn" when it arrives (its "shown" time is the
client's clock then), presses go down at random moments of the client's own choosing
(more of them at the end of the run, as a trainer celebrates), each step's "shown" report
follows it by the credit window with the client's clock (``docs/protocol.md``), and a
``stop`` is confirmed with the client's time of stopping. Everything it stamps is kept in
``ClientLog``, so that a test can compute each press's credit from the client's times alone.
"""

from __future__ import annotations

import asyncio
import re
import time
from dataclasses import dataclass, field
from typing import Any

import httpx
import numpy as np
import orjson
import websockets

from agent.gridworld import ACTIONS, TaskSpec, make_task, optimal_actions
from kermitbot.clients import protocol as client


@dataclass
class ClientLog:
    """One run as the client saw it, on the client's clock (seconds)."""

    shown: dict[int, float] = field(default_factory=dict)  # step → when it was drawn
    presses: dict[int, tuple[float, int]] = field(default_factory=dict)  # seq → (t, value)
    stopped: float | None = None
    steps_received_at: dict[int, float] = field(default_factory=dict)


@dataclass
class ScriptedParticipant:
    base: str
    slug: str
    name: str
    seed: int
    ws_base: str | None = None
    """Where the websocket goes (e.g. through a slow proxy); the HTTP base if None."""
    logs: dict[str, ClientLog] = field(default_factory=dict)
    seq: int = 0
    credit_window_s: float = 0.4
    clock_guard_s: float = 0.02
    phase: str | None = None
    stopped: set[str] = field(default_factory=set)
    held: dict[tuple[str, int], dict[str, Any]] = field(default_factory=dict)
    """"shown" reports waiting for their step's credit window to pass, as the page's do."""

    async def run(self, timeout_s: float = 120.0) -> None:
        async with httpx.AsyncClient(base_url=self.base, timeout=30) as http:
            response = await http.get(f"/study/{self.slug}", params={"PROLIFIC_PID": self.name})
            assert response.status_code == 303, response.text
            token = response.headers["location"].rsplit("/", 1)[-1]
            await http.post(f"/p/{token}/consent", data={"agree": "yes"})
            await http.post(f"/p/{token}/instructions")
        url = re.sub(r"^http", "ws", self.ws_base or self.base) + f"/ws/{token}"
        self.rng = np.random.default_rng(self.seed)
        self.outgoing: asyncio.Queue[bytes] = asyncio.Queue()
        async with websockets.connect(url, compression=None) as ws:
            sender = asyncio.ensure_future(self._send_all(ws))
            try:
                await asyncio.wait_for(self._converse(ws), timeout_s)
            finally:
                sender.cancel()

    async def _send_all(self, ws: Any) -> None:
        while True:
            await ws.send((await self.outgoing.get()).decode())

    def send(self, message: dict[str, Any]) -> None:
        """Queue a message; one sender keeps them in the order they were stamped."""
        self.outgoing.put_nowait(orjson.dumps(message))

    async def _converse(self, ws: Any) -> None:
        task = None
        while True:
            message = orjson.loads(await ws.recv())
            kind = message["type"]
            if kind == "hello":
                self.phase = message["phase"]
                if message["credit_window_ms"] is not None:
                    self.credit_window_s = message["credit_window_ms"] / 1000
                self.clock_guard_s = message["clock_guard_ms"] / 1000
                task = make_task(
                    TaskSpec(map_name=message["map"]["name"], pit=bool(message["map"]["pit"]))
                )
                self.send(client.ready())
                if self.phase == "control":
                    self._move(task, message["position"])
                else:
                    self.logs.setdefault(self.phase, ClientLog())
            elif kind == "step" and message["phase"] == "control" and task is not None:
                cell = list(task.cells[task.start]) if message["goal"] else message["cell"]
                if message["goals"] < 2:
                    self._move(task, cell)
            elif kind == "step":
                self._draw(message)
            elif kind == "stop":
                self._stop(message["phase"])
            elif kind == "run_end" and message.get("url"):
                return

    def _move(self, task: Any, cell: list[int]) -> None:
        best = optimal_actions(task)[task.state_of(tuple(cell))]
        self.send(client.move(ACTIONS[best[0]]))

    def _draw(self, message: dict[str, Any]) -> None:
        phase, step = message["phase"], message["step"]
        log = self.logs[phase]
        now = time.time()
        log.shown[step] = now
        self.held[(phase, step)] = client.shown(step, now, phase)
        loop = asyncio.get_running_loop()
        due = client.shown_report_at(now, self.credit_window_s, self.clock_guard_s)
        loop.call_later(due - now, self._send_held, (phase, step))
        last = message["steps_left"] == 0  # the run ends after this step's interval
        presses = int(self.rng.integers(0, 3)) if not last else 6
        for _ in range(presses):
            after = float(self.rng.uniform(0.0, 1.0 if not last else 0.8))
            value = 1 if self.rng.random() < 0.7 else -1
            loop.call_later(after, self._press, phase, step, value)

    def _press(self, phase: str, step: int, value: int) -> None:
        if phase in self.stopped or phase != self.phase:
            return  # the page takes no presses once it has stopped
        self.seq += 1
        t = time.time()
        self.logs[phase].presses[self.seq] = (t, value)
        self.send(client.press(self.seq, value, t, step, phase))

    def _send_held(self, key: tuple[str, int]) -> None:
        message = self.held.pop(key, None)
        if message is not None:
            self.send({**message, "clock": time.time() - self.clock_guard_s})

    def _stop(self, phase: str) -> None:
        for key in list(self.held):  # the last step's time on screen, before the run's end
            self._send_held(key)
        self.stopped.add(phase)
        t = time.time()
        self.logs[phase].stopped = t
        self.send(client.stopped(t, phase))


def credits_by_the_rule(
    log: ClientLog, low: float = 0.15, high: float = 0.40
) -> dict[tuple[int, int], float]:
    """{(press seq, step): share} from the client's own times alone, written out from the
    papers' rule: a press at τ credits the step on screen during [t_k, t_{k+1}) with the part
    of [τ − high, τ − low] it covers, over high − low; the last step ends at the stop."""
    assert log.stopped is not None
    starts = [log.shown[k] for k in sorted(log.shown)]
    ends = [*starts[1:], log.stopped]
    expected: dict[tuple[int, int], float] = {}
    for seq, (tau, _) in log.presses.items():
        for step, (start, end) in enumerate(zip(starts, ends, strict=True)):
            overlap = min(tau - low, end) - max(tau - high, start)
            if overlap > 0:
                expected[(seq, step)] = overlap / (high - low)
    return expected
