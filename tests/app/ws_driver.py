"""Drives one participant through the live stages over a TestClient websocket."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from starlette.testclient import WebSocketTestSession

from agent.gridworld import ACTIONS, optimal_actions
from kermitbot.clients import protocol as client
from kermitbot.clients.protocol import Inbox, task_shown


class Trainer:
    """Reports every step as shown and rewards or punishes it; answers ``stop`` as the page
    does (unless ``answer_stop`` is False); counts what it saw. Its clock: step k is shown at
    ``clock + 0.8·k``, and it stops one step period after the last step it showed."""

    def __init__(
        self, ws: WebSocketTestSession, clock: float = 1_700_000_000.0, answer_stop: bool = True
    ) -> None:
        self.ws = ws
        self.clock = clock
        self.answer_stop = answer_stop
        self.last_shown: float | None = None
        self.seq = 0
        self.steps: list[dict[str, Any]] = []
        self.inbox = Inbox()

    def receive(self) -> dict[str, Any]:
        message = self.inbox.take(self.ws.receive_json())
        if message["type"] == "stop" and self.answer_stop:
            t = (self.last_shown if self.last_shown is not None else self.clock) + 0.8
            self.ws.send_json(client.stopped(t, message["phase"]))
        return message

    @property
    def errors(self) -> list[dict[str, Any]]:
        return self.inbox.errors

    @property
    def stops(self) -> list[dict[str, Any]]:
        return self.inbox.stops

    def until(self, kind: str) -> dict[str, Any]:
        while True:
            message = self.receive()
            if message["type"] == kind:
                return message

    def drive_control(self, goals: int = 2) -> dict[str, Any]:
        """Drive to the water ``goals`` times by a shortest path of the map the page shows."""
        hello = self.until("hello")
        assert hello["phase"] == "control"
        self.ws.send_json(client.ready())
        task = task_shown(hello["map"])
        best = optimal_actions(task)
        position = tuple(hello["position"])
        for _ in range(goals):
            while True:
                action = best[task.state_of(position)][0]
                self.ws.send_json(client.move(ACTIONS[action]))
                step = self.until("step")
                assert step["phase"] == "control"
                if step["goal"]:
                    position = tuple(hello["map"]["start"])
                    break
                position = tuple(step["cell"])
        return self.until("run_end")

    def through_practice(self) -> None:
        """Drive the control period and train through the practice session."""
        self.drive_control()
        self.train()

    def settle(self) -> None:
        """Wait until every "shown" report sent so far is acknowledged (all are recorded)."""
        wanted = {(m["phase"], m["step"]) for m in self.steps}
        while wanted - self.inbox.shown_acked:
            self.receive()

    def train(
        self,
        press_every: int = 1,
        value: int = 1,
        max_steps: int | None = None,
        judge: Callable[[dict[str, Any]], int] | None = None,
    ) -> dict[str, Any]:
        """Start the phase announced by the next hello and answer every step until run_end
        (with ``value``, or with what ``judge`` says of the step)."""
        hello = self.until("hello")
        self.ws.send_json(client.ready())
        last = self.answer(press_every, value, max_steps, judge)
        if last["type"] == "run_end":
            last["hello"] = hello
        return last

    def answer(
        self,
        press_every: int = 1,
        value: int = 1,
        max_steps: int | None = None,
        judge: Callable[[dict[str, Any]], int] | None = None,
    ) -> dict[str, Any]:
        """Report every step as shown and press on every ``press_every``-th, until run_end
        (or ``max_steps`` steps); returns that last message."""
        count = 0
        while True:
            message = self.receive()
            if message["type"] == "run_end":
                return message
            if message["type"] != "step":
                continue
            self.steps.append(message)
            count += 1
            shown = self.clock + 0.8 * message["step"]
            self.last_shown = shown
            phase = message["phase"]
            self.ws.send_json(client.shown(message["step"], shown, phase))
            if message["step"] % press_every == 0:
                if judge is not None:
                    value = judge(message)
                self.seq += 1
                self.ws.send_json(
                    client.press(self.seq, value, shown + 0.5, message["step"], phase)
                )
            if max_steps is not None and count >= max_steps:
                return message
