"""Drives one participant through the live stages over a TestClient websocket."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from starlette.testclient import WebSocketTestSession

from .factories import SHORTEST_PATH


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
        self.stops: list[dict[str, Any]] = []
        self.seq = 0
        self.steps: list[dict[str, Any]] = []
        self.acks: list[dict[str, Any]] = []
        self.errors: list[dict[str, Any]] = []

    def receive(self) -> dict[str, Any]:
        message: dict[str, Any] = self.ws.receive_json()
        if message["type"] == "ack":
            self.acks.append(message)
        self.acks += message.get("acks", [])  # "shown" acknowledgements ride on any message
        if message["type"] == "error":
            self.errors.append(message)
        if message["type"] == "stop":
            self.stops.append(message)
            if self.answer_stop:
                t = (self.last_shown if self.last_shown is not None else self.clock) + 0.8
                self.ws.send_json({"type": "stopped", "t": t, "phase": message["phase"]})
        return message

    def until(self, kind: str) -> dict[str, Any]:
        while True:
            message = self.receive()
            if message["type"] == kind:
                return message

    def drive_control(self, goals: int = 2) -> dict[str, Any]:
        hello = self.until("hello")
        assert hello["phase"] == "control"
        self.ws.send_json({"type": "ready"})
        for _ in range(goals):
            for action in SHORTEST_PATH:
                self.ws.send_json({"type": "move", "action": action})
                assert self.until("step")["phase"] == "control"
        return self.until("run_end")

    def through_practice(self) -> None:
        """Drive the control period and train through the practice session."""
        self.drive_control()
        self.train()

    def settle(self) -> None:
        """Wait until every "shown" report sent so far is acknowledged (all are recorded)."""
        wanted = {(m["phase"], m["step"]) for m in self.steps}
        while wanted - {(a.get("phase"), a.get("shown")) for a in self.acks}:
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
        self.ws.send_json({"type": "ready"})
        count = 0
        while True:
            message = self.receive()
            if message["type"] == "run_end":
                message["hello"] = hello
                return message
            if message["type"] != "step":
                continue
            self.steps.append(message)
            count += 1
            shown = self.clock + 0.8 * message["step"]
            self.last_shown = shown
            phase = message["phase"]
            self.ws.send_json(
                {"type": "shown", "step": message["step"], "t": shown, "phase": phase}
            )
            if message["step"] % press_every == 0:
                if judge is not None:
                    value = judge(message)
                self.seq += 1
                self.ws.send_json(
                    {
                        "type": "feedback",
                        "seq": self.seq,
                        "value": value,
                        "key": "/" if value > 0 else "z",
                        "t": shown + 0.5,
                        "step": message["step"],
                        "phase": phase,
                    }
                )
            if max_steps is not None and count >= max_steps:
                return message
