"""``kermitbot bots``: simulated participants driving a live server at real speed.

Each bot takes the path a person takes: the recruitment link (with Prolific-style
parameters), consent, instructions, the control period (driving the shortest path to the
water), practice and training over the websocket with a simulated trainer from
``agent.trainers`` pressing keys at real times, the survey, and the completion page. Its
participant timeline is the wall clock in epoch seconds, as a browser's is.
"""

from __future__ import annotations

import asyncio
import json
import re
import time
from dataclasses import dataclass, field
from typing import Any

import httpx
import numpy as np
import websockets

from agent.gridworld import ACTIONS, TaskSpec, make_task, optimal_actions
from agent.trainers import SeenStep, SimulatedTrainer, get_population

CODE_PATTERN = re.compile(r'id="completion-code">([^<]+)<')


@dataclass
class BotResult:
    index: int
    token: str = ""
    completed: bool = False
    code: str | None = None
    steps: dict[str, int] = field(default_factory=dict)
    presses: int = 0
    error: str | None = None


class Bot:
    def __init__(self, base_url: str, slug: str, index: int, population: str, seed: int) -> None:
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
        response = await http.get(f"/study/{self.slug}", params=params, follow_redirects=False)
        if response.status_code != 303:
            raise RuntimeError(f"not admitted ({response.status_code}): {response.text[:200]}")
        token = response.headers["location"].rsplit("/", 1)[-1]
        (await http.get(f"/p/{token}")).raise_for_status()
        self.result.token = token
        (await http.post(f"/p/{token}/consent", data={"agree": "yes"})).raise_for_status()
        (await http.post(f"/p/{token}/instructions")).raise_for_status()
        return token

    async def send(self, ws: Any, message: dict[str, Any]) -> None:
        async with self.send_lock:
            await ws.send(json.dumps({"v": 1, **message}))

    async def live(self, token: str) -> None:
        url = re.sub(r"^http", "ws", self.base_url) + f"/ws/{token}"
        async with websockets.connect(url, max_size=2**20) as ws:
            trainer: SimulatedTrainer | None = None
            task = None
            pending: set[asyncio.Task[None]] = set()
            while True:
                message = json.loads(await ws.recv())
                kind = message["type"]
                if kind == "hello":
                    task = make_task(
                        TaskSpec(map_name=message["map"]["name"], pit=bool(message["map"]["pit"]))
                    )
                    trainer = None
                    self.goals_needed = message["goals_needed"] or 0
                    if message["phase"] != "control":
                        trainer = SimulatedTrainer(task, self.population.draw(self.rng), self.rng)
                    await self.send(ws, {"type": "ready"})
                    if message["phase"] == "control":
                        await self.drive(ws, task, message["position"])
                elif kind == "step" and message["phase"] == "control" and task is not None:
                    if message["goals"] >= self.goals_needed:
                        continue  # the control period is over
                    cell = list(task.cells[task.start]) if message["goal"] else message["cell"]
                    await self.drive(ws, task, cell)
                elif kind == "step" and trainer is not None and task is not None:
                    self.result.steps[message["phase"]] = message["step"] + 1
                    self.on_screen = message["step"]
                    shown = time.time()
                    await self.send(ws, {"type": "shown", "step": message["step"], "t": shown})
                    seen = SeenStep(
                        message["step"],
                        tuple(message["prev"]),
                        tuple(message["cell"]),
                        ACTIONS.index(message["action"]),
                        message["goal"],
                        message["pit"],
                    )
                    for at, value in trainer.react(seen, shown):
                        job = asyncio.create_task(self.press(ws, at, value))
                        pending.add(job)
                        job.add_done_callback(pending.discard)
                elif kind == "run_end" and message.get("url"):
                    for job in list(pending):
                        job.cancel()
                    return
                elif kind == "error" and message["code"] in ("abandoned", "replaced"):
                    raise RuntimeError(message["message"])

    async def drive(self, ws: Any, task: Any, cell: list[int]) -> None:
        """Control period: one move along a shortest path to the water."""
        state = task.state_of(tuple(cell))
        best = optimal_actions(task)[state]
        if best:
            await self.send(ws, {"type": "move", "action": ACTIONS[best[0]]})

    async def press(self, ws: Any, at: float, value: float) -> None:
        await asyncio.sleep(max(0.0, at - time.time()))
        step = self.on_screen
        self.seq += 1
        self.result.presses += 1
        key = "/" if value > 0 else "z"
        await self.send(
            ws,
            {
                "type": "feedback",
                "seq": self.seq,
                "value": int(value),
                "key": key,
                "t": time.time(),
                "step": step,
            },
        )

    async def finish(self, http: httpx.AsyncClient, token: str) -> None:
        answers = {"strategy": "simulated bot", "learning": "3", "problems": ""}
        response = await http.post(f"/p/{token}/survey", data=answers)
        response.raise_for_status()
        match = CODE_PATTERN.search(response.text)
        self.result.code = match.group(1) if match else None
        self.result.completed = match is not None


async def run_bots(
    base_url: str,
    slug: str,
    count: int,
    population: str = "crowd",
    seed: int = 0,
    stagger_s: float = 0.05,
) -> list[BotResult]:
    async def one(index: int) -> BotResult:
        await asyncio.sleep(index * stagger_s)
        return await Bot(base_url, slug, index, population, seed).run()

    return list(await asyncio.gather(*(one(i) for i in range(count))))
