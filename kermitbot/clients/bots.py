"""``kermitbot bots``: simulated participants driving a live server at real speed.

Each bot takes the path a person takes: the recruitment link (with Prolific-style
parameters), consent, instructions, the control period (driving the shortest path to the
water), practice and training over the websocket with a simulated trainer from
``agent.trainers`` pressing keys at real times, the survey, and the completion page. Its
participant timeline is the wall clock in epoch seconds, as a browser's is.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import re
import time
from collections import Counter
from dataclasses import dataclass, field
from typing import Any

import httpx
import numpy as np
import websockets

from agent.gridworld import ACTIONS, Task, optimal_actions
from agent.trainers import DEFAULT_POPULATION, SeenStep, SimulatedTrainer, get_population
from kermitbot.clients import protocol as client
from kermitbot.clients.protocol import Outbox, outbox_key
from kermitbot.study.survey import SURVEY

CODE_PATTERN = re.compile(r'id="completion-code">([^<]+)<')


@dataclass
class BotResult:
    index: int
    token: str = ""
    completed: bool = False
    code: str | None = None
    steps: dict[str, int] = field(default_factory=dict)
    presses: int = 0
    reconnects: int = 0
    acknowledged: set[str] = field(default_factory=set)
    """Outbox keys (press:SEQ, shown:PHASE:STEP) the server acknowledged: all must be stored."""
    longest_wait_s: float = 0.0
    """The longest time between two steps of one run, as the bot received them (a step's
    period, the pause after the water, and any time the server was away)."""
    told: Counter[str] = field(default_factory=Counter)
    """The codes of the server's ``error`` messages, and how often each came (``saving``…)."""
    error: str | None = None


class Bot:
    def __init__(
        self,
        base_url: str,
        slug: str,
        index: int,
        population: str,
        seed: int,
        reconnect_for: float = 60.0,
    ) -> None:
        self.base_url = base_url.rstrip("/")
        self.slug = slug
        self.index = index
        self.population = get_population(population)
        self.rng = np.random.default_rng([seed, index])
        self.seed = seed
        self.result = BotResult(index)
        self.send_lock = asyncio.Lock()
        self.seq = 0
        self.on_screen = -1
        self.goals_needed = 0
        self.reconnect_for = reconnect_for
        self.ws: Any = None
        self.synced = False
        """The current connection has had the outbox since its ``hello`` (as the page's)."""
        self.resend_queue: list[str] = []
        """Outbox keys to send again, in the outbox's order, paced (as the page's)."""
        self.draining: asyncio.Task[None] | None = None
        self.greeted = False
        """The current connection has been sent a ``hello``: it serves the session."""
        self.phase: str | None = None
        self.task: Task | None = None
        self.trainer: SimulatedTrainer | None = None
        self.outbox = Outbox(self.result.acknowledged)
        self.shown_sent: set[tuple[str, int]] = set()
        self.held: dict[tuple[str, int], dict[str, Any]] = {}
        """"shown" reports waiting for their step's credit window to pass, as the page's do."""
        self.pending: set[asyncio.Task[None]] = set()
        self.stopped: set[str] = set()  # phases whose run the bot was asked to stop
        self.credit_window_s = 0.0
        self.clock_guard_s = 0.0
        self.last_step_at: tuple[str, float] | None = None
        """The phase and time (monotonic) of the last step received."""

    async def run(self) -> BotResult:
        try:
            async with httpx.AsyncClient(
                base_url=self.base_url, timeout=30, follow_redirects=True
            ) as http:
                token = await self.enter(http)
                await self.live(token)
                await self.finish(http, token)
        except Exception as error:  # reported per bot, so one failure does not stop the rest
            self.result.error = f"{type(error).__name__}: {error}"
        return self.result

    async def enter(self, http: httpx.AsyncClient) -> str:
        params = {
            "PROLIFIC_PID": f"bot-{self.seed}-{self.index}",
            "STUDY_ID": "kermitbot-bots",
            "SESSION_ID": f"bot-session-{self.index}",
        }
        response = await self.http(
            http, "GET", f"/study/{self.slug}", params=params, follow_redirects=False
        )
        if response.status_code != 303:
            raise RuntimeError(f"not admitted ({response.status_code}): {response.text[:200]}")
        token = response.headers["location"].rsplit("/", 1)[-1]
        (await self.http(http, "GET", f"/p/{token}")).raise_for_status()
        self.result.token = token
        (
            await self.http(http, "POST", f"/p/{token}/consent", data={"agree": "yes"})
        ).raise_for_status()
        (await self.http(http, "POST", f"/p/{token}/instructions")).raise_for_status()
        return token

    async def send(self, ws: Any, message: dict[str, Any]) -> None:
        async with self.send_lock:
            await ws.send(json.dumps(message))

    async def live(self, token: str) -> None:
        """The live stages over one websocket, reconnecting (and resending every message the
        server has not acknowledged) whenever the connection or the server goes away."""
        url = re.sub(r"^http", "ws", self.base_url) + f"/ws/{token}"
        away_since: float | None = None  # since when no connection has served the session
        while True:
            try:
                async with websockets.connect(url, max_size=2**20, open_timeout=5) as ws:
                    self.ws, self.synced = ws, False
                    resending = asyncio.create_task(self.resend_overdue(ws))
                    try:
                        if await self.converse(ws):
                            return
                    finally:
                        resending.cancel()
            except (
                OSError,
                TimeoutError,
                websockets.ConnectionClosed,
                websockets.InvalidHandshake,
            ):
                pass
            self.ws = None
            self.result.reconnects += 1
            if self.greeted:  # the last connection served the session: away from now on
                away_since, self.greeted = None, False
            away_since = away_since if away_since is not None else time.monotonic()
            if time.monotonic() - away_since > self.reconnect_for:
                raise RuntimeError("the server stayed away too long")
            await asyncio.sleep(0.2)

    async def converse(self, ws: Any) -> bool:
        """One connection's messages; True once training is over."""
        while True:
            message = json.loads(await ws.recv())
            kind = message["type"]
            self.outbox.take(message)  # "shown" acknowledgements ride on any message
            if kind == "hello":
                await self.on_hello(ws, message)
            elif kind == "step" and message["phase"] == "control" and self.task is not None:
                if message["goals"] >= self.goals_needed:
                    continue  # the control period is over
                cell = (
                    list(self.task.cells[self.task.start]) if message["goal"] else message["cell"]
                )
                await self.drive(ws, self.task, cell)
            elif kind == "step" and self.trainer is not None:
                await self.on_step(message, react=True)
            elif kind == "stop":
                await self.stop(message["phase"])
            elif kind == "run_end":
                self.outbox.run_ended(message["phase"])  # the answer to ``stop`` is done
                if message.get("url"):
                    for job in list(self.pending):
                        job.cancel()
                    return True
            elif kind == "redirect":  # the live stages are over (the page follows it)
                for job in list(self.pending):
                    job.cancel()
                return True
            elif kind == "error":
                self.result.told[message["code"]] += 1
                if message["code"] in ("abandoned", "replaced"):
                    raise RuntimeError(message["message"])

    async def resend_overdue(self, ws: Any) -> None:
        """As the page does, every half ``RESEND_AFTER_S``: what has waited that long for its
        acknowledgement is queued to be sent again."""
        while True:
            await asyncio.sleep(client.RESEND_AFTER_S / 2)
            self.queue_resends([outbox_key(m) for m in self.outbox.overdue(time.monotonic())])

    def queue_resends(self, keys: list[str]) -> None:
        """Queue reports to be sent again, kept in the outbox's order, at ``RESEND_PER_S``."""
        queued = {*self.resend_queue, *keys}
        self.resend_queue = [key for key in self.outbox.waiting_keys() if key in queued]
        if self.draining is None and self.resend_queue:
            self.draining = asyncio.create_task(self.drain_resends())

    async def drain_resends(self) -> None:
        try:
            while self.resend_queue and self.ws is not None and self.synced:
                message = self.outbox.get(self.resend_queue.pop(0))
                if message is None:
                    continue  # acknowledged meanwhile
                with contextlib.suppress(websockets.ConnectionClosed):
                    await self.send(self.ws, message)
                await asyncio.sleep(1 / client.RESEND_PER_S)
        finally:
            self.draining = None

    async def on_hello(self, ws: Any, message: dict[str, Any]) -> None:
        self.greeted = True
        phase = message["phase"]
        if phase != self.phase:  # a new phase (not a reconnect into the same one)
            self.phase = phase
            self.task = client.task_shown(message["map"])
            self.trainer = None
            if phase != "control":
                self.trainer = SimulatedTrainer(self.task, self.population.draw(self.rng), self.rng)
        self.goals_needed = message["goals_needed"] or 0
        self.credit_window_s = (message["credit_window_ms"] or 0) / 1000
        self.clock_guard_s = message["clock_guard_ms"] / 1000
        # as the page does: what is on screen is now this phase's last step, or nothing yet
        # (a press reacting to the last phase's step must not name that step in this phase)
        last = message.get("last_step")
        self.on_screen = last["step"] if last is not None else -1
        await self.send(ws, client.ready())
        self.synced = True
        self.queue_resends(self.outbox.waiting_keys())
        await self.send_all_held()
        if phase == "control" and self.task is not None:
            await self.drive(ws, self.task, message["position"])
        elif last is not None and (phase, last["step"]) not in self.shown_sent:
            await self.on_step(last, react=False)  # committed, then the server went down

    async def on_step(self, message: dict[str, Any], react: bool) -> None:
        phase, step = message["phase"], message["step"]
        if react:  # a step received now (not one shown again after a reconnection)
            now = time.monotonic()
            if self.last_step_at is not None and self.last_step_at[0] == phase:
                waited = now - self.last_step_at[1]
                self.result.longest_wait_s = max(self.result.longest_wait_s, waited)
            self.last_step_at = (phase, now)
        self.result.steps[phase] = step + 1
        self.on_screen = step
        shown = time.time()
        self.shown_sent.add((phase, step))
        # as the page does: the report waits until the step's credit window has passed on the
        # bot's clock, and carries that clock
        self.held[(phase, step)] = client.shown(step, shown, phase)
        due = client.shown_report_at(shown, self.credit_window_s, self.clock_guard_s)
        report = asyncio.create_task(self.send_held((phase, step), due))
        self.pending.add(report)
        report.add_done_callback(self.pending.discard)
        if not react or self.trainer is None:
            return
        seen = SeenStep(
            step,
            tuple(message["prev"]),
            tuple(message["cell"]),
            ACTIONS.index(message["action"]),
            message["goal"],
            message["pit"],
        )
        for at, value in self.trainer.react(seen, shown):
            job = asyncio.create_task(self.press(at, value))
            self.pending.add(job)
            job.add_done_callback(self.pending.discard)

    async def send_reliably(self, message: dict[str, Any]) -> None:
        """As the page does: never ahead of a report waiting to be resent (each vouches that
        every press before its time has been sent)."""
        self.outbox.put(message)
        if self.ws is None or not self.synced:
            return  # the next hello's resend sends it, in order
        if self.resend_queue or self.draining is not None:
            self.queue_resends([outbox_key(message)])
            return
        with contextlib.suppress(websockets.ConnectionClosed):  # resent after the reconnect
            await self.send(self.ws, message)

    async def drive(self, ws: Any, task: Any, cell: list[int]) -> None:
        """Control period: one move along a shortest path to the water."""
        state = task.state_of(tuple(cell))
        best = optimal_actions(task)[state]
        if best:
            await self.send(ws, client.move(ACTIONS[best[0]]))

    async def send_held(self, key: tuple[str, int], at: float | None = None) -> None:
        """The held "shown" report ``key``, at time ``at`` (now if None), with the clock."""
        if at is not None:
            await asyncio.sleep(max(0.0, at - time.time()))
        message = self.held.pop(key, None)
        if message is not None:
            await self.send_reliably({**message, "clock": time.time() - self.clock_guard_s})

    async def send_all_held(self) -> None:
        for key in list(self.held):
            await self.send_held(key)

    async def stop(self, phase: str) -> None:
        """The run's end: no more presses for it; the time of stopping, sent until answered
        (a repeated ``stop``, after a reconnection, gets the same time)."""
        await self.send_all_held()  # the last step's time on screen, before the run's end
        self.stopped.add(phase)
        message = self.outbox.get(f"stopped:{phase}") or client.stopped(time.time(), phase)
        await self.send_reliably(message)

    async def press(self, at: float, value: float) -> None:
        await asyncio.sleep(max(0.0, at - time.time()))
        if self.on_screen < 0 or self.phase in self.stopped:
            return  # the page takes no presses before a step is on screen, nor after the end
        self.seq += 1
        self.result.presses += 1
        assert self.phase is not None
        await self.send_reliably(
            client.press(self.seq, int(value), time.time(), self.on_screen, self.phase)
        )

    async def http(
        self, http: httpx.AsyncClient, method: str, url: str, **options: Any
    ) -> httpx.Response:
        """A request that waits out a server restart (a few seconds) before giving up."""
        deadline = time.monotonic() + self.reconnect_for
        while True:
            try:
                return await http.request(method, url, **options)
            except httpx.TransportError:
                if time.monotonic() > deadline:
                    raise
                await asyncio.sleep(0.2)

    async def finish(self, http: httpx.AsyncClient, token: str) -> None:
        answers = {
            q.key: q.choices[len(q.choices) // 2] if q.choices else "simulated bot" for q in SURVEY
        }
        response = await self.http(http, "POST", f"/p/{token}/survey", data=answers)
        response.raise_for_status()
        match = CODE_PATTERN.search(response.text)
        self.result.code = match.group(1) if match else None
        self.result.completed = match is not None


async def run_bots(
    base_url: str,
    slug: str,
    count: int,
    population: str = DEFAULT_POPULATION,
    seed: int = 0,
    stagger_s: float = 0.05,
    reconnect_for: float = 60.0,
) -> list[BotResult]:
    async def one(index: int) -> BotResult:
        await asyncio.sleep(index * stagger_s)
        return await Bot(base_url, slug, index, population, seed, reconnect_for).run()

    return list(await asyncio.gather(*(one(i) for i in range(count))))
