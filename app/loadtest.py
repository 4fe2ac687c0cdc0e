"""``kermitbot loadtest``: many participants over real websockets, from several processes.

Each simulated participant enters by the recruitment link, consents, drives the control
period and then answers every step (a "shown" report, and a key press on some steps) for
the test's duration. Measured at the participants' end, on loopback: the error of each
step interval against the server's step period, the time from a key press to its
acknowledgement (the server acknowledges only after the press is committed), and presses
lost (never acknowledged) or duplicated (acknowledged twice). With ``--server-pid``, the
server's CPU time and resident memory are read from /proc.
"""

from __future__ import annotations

import asyncio
import json
import multiprocessing
import os
import re
import time
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import websockets

from agent.gridworld import ACTIONS, TaskSpec, make_task, optimal_actions

PRESS_PROBABILITY = 0.4


@dataclass
class Measurements:
    intervals_ms: list[float] = field(default_factory=list)
    ack_ms: list[float] = field(default_factory=list)
    sent: int = 0
    acked: int = 0
    duplicates: int = 0
    failures: list[str] = field(default_factory=list)
    step_ms: float = 800.0

    def merge(self, other: Measurements) -> None:
        self.intervals_ms += other.intervals_ms
        self.ack_ms += other.ack_ms
        self.sent += other.sent
        self.acked += other.acked
        self.duplicates += other.duplicates
        self.failures += other.failures
        self.step_ms = other.step_ms


async def participant(base: str, slug: str, name: str, until: float, out: Measurements) -> None:
    async with httpx.AsyncClient(base_url=base, timeout=60, follow_redirects=False) as http:
        response = await http.get(
            f"/study/{slug}", params={"PROLIFIC_PID": name, "STUDY_ID": "load", "SESSION_ID": name}
        )
        if response.status_code != 303:
            out.failures.append(f"{name}: not admitted ({response.status_code})")
            return
        token = response.headers["location"].rsplit("/", 1)[-1]
        await http.post(f"/p/{token}/consent", data={"agree": "yes"})
        await http.post(f"/p/{token}/instructions")
    rng = np.random.default_rng(zlib.crc32(name.encode()))
    url = re.sub(r"^http", "ws", base) + f"/ws/{token}"
    pending: dict[int, float] = {}
    acked: set[int] = set()
    seq = 0
    last_step_at: float | None = None
    async with websockets.connect(url, max_size=2**20, open_timeout=60, compression=None) as ws:
        task = None
        while time.monotonic() < until:
            try:
                raw = await asyncio.wait_for(ws.recv(), timeout=max(0.01, until - time.monotonic()))
            except TimeoutError:
                break
            now = time.monotonic()
            message = json.loads(raw)
            kind = message["type"]
            if kind == "hello":
                out.step_ms = float(message["step_ms"])
                task = make_task(
                    TaskSpec(map_name=message["map"]["name"], pit=bool(message["map"]["pit"]))
                )
                await ws.send(json.dumps({"type": "ready"}))
                last_step_at = None
                if message["phase"] == "control":
                    await move(ws, task, message["position"])
            elif kind == "step" and message["phase"] == "control" and task is not None:
                cell = list(task.cells[task.start]) if message["goal"] else message["cell"]
                if message["goals"] < 2:
                    await move(ws, task, cell)
            elif kind == "step":
                if last_step_at is not None:
                    out.intervals_ms.append((now - last_step_at) * 1000 - out.step_ms)
                last_step_at = now
                t = time.time()
                await ws.send(
                    json.dumps(
                        {
                            "type": "shown",
                            "step": message["step"],
                            "t": t,
                            "phase": message["phase"],
                        }
                    )
                )
                if rng.random() < PRESS_PROBABILITY:
                    seq += 1
                    pending[seq] = time.monotonic()
                    press = {
                        "type": "feedback",
                        "seq": seq,
                        "value": 1,
                        "key": "/",
                        "t": t + 0.3,
                        "step": message["step"],
                    }
                    await ws.send(json.dumps({**press, "phase": message["phase"]}))
                    out.sent += 1
            elif kind == "ack" and "seq" in message:
                number = message["seq"]
                if number in acked:
                    out.duplicates += 1
                elif number in pending:
                    out.ack_ms.append((now - pending.pop(number)) * 1000)
                    acked.add(number)
                    out.acked += 1
        # give the last presses time to be acknowledged
        settle = time.monotonic() + 2.0
        while pending and time.monotonic() < settle:
            try:
                message = json.loads(
                    await asyncio.wait_for(ws.recv(), timeout=settle - time.monotonic())
                )
            except TimeoutError:
                break
            if message["type"] == "ack" and message.get("seq") in pending:
                out.ack_ms.append((time.monotonic() - pending.pop(message["seq"])) * 1000)
                out.acked += 1


async def move(ws: Any, task: Any, cell: list[int]) -> None:
    best = optimal_actions(task)[task.state_of(tuple(cell))]
    if best:
        await ws.send(json.dumps({"type": "move", "action": ACTIONS[best[0]]}))


def worker(args: tuple[str, str, list[str], float, float]) -> Measurements:
    base, slug, names, duration, stagger = args
    out = Measurements()

    async def main() -> None:
        until = time.monotonic() + duration

        async def one(i: int, name: str) -> None:
            await asyncio.sleep(i * stagger)
            try:
                await participant(base, slug, name, until, out)
            except Exception as error:  # counted, so one failure does not end the test
                out.failures.append(f"{name}: {type(error).__name__}: {error}")

        await asyncio.gather(*(one(i, n) for i, n in enumerate(names)))

    asyncio.run(main())
    return out


def server_usage(pid: int) -> tuple[float, int]:
    """(CPU seconds used so far, resident memory in bytes) of a local process."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    ticks = int(fields[11]) + int(fields[12])
    rss_pages = int(Path(f"/proc/{pid}/statm").read_text().split()[1])
    return ticks / os.sysconf("SC_CLK_TCK"), rss_pages * os.sysconf("SC_PAGE_SIZE")


def run_loadtest(
    base: str,
    slug: str,
    participants: int,
    duration: float,
    processes: int,
    server_pid: int | None,
    run_id: str,
) -> dict[str, Any]:
    names = [f"load-{run_id}-{i}" for i in range(participants)]
    chunks = [names[i::processes] for i in range(processes)]
    stagger = min(0.05, 10.0 / max(1, participants))
    before = server_usage(server_pid) if server_pid else None
    began = time.monotonic()
    with multiprocessing.get_context("spawn").Pool(processes) as pool:
        parts = pool.map(
            worker,
            [(base, slug, chunk, duration, stagger * processes) for chunk in chunks if chunk],
        )
    wall = time.monotonic() - began
    total = Measurements()
    for part in parts:
        total.merge(part)
    errors = np.abs(np.array(total.intervals_ms)) if total.intervals_ms else np.zeros(1)
    acks = np.array(total.ack_ms) if total.ack_ms else np.zeros(1)
    report: dict[str, Any] = {
        "participants": participants,
        "duration_s": duration,
        "step_ms": total.step_ms,
        "step_intervals": len(total.intervals_ms),
        "step_interval_error_ms": {
            "p50": float(np.percentile(errors, 50)),
            "p99": float(np.percentile(errors, 99)),
            "max": float(errors.max()),
        },
        "feedback_to_commit_ms": {
            "p50": float(np.percentile(acks, 50)),
            "p99": float(np.percentile(acks, 99)),
        },
        "presses_sent": total.sent,
        "presses_lost": total.sent - total.acked,
        "presses_duplicated": total.duplicates,
        "failures": total.failures[:10],
        "failed_participants": len(total.failures),
    }
    if before is not None and server_pid:
        after = server_usage(server_pid)
        report["server_cpu_percent"] = 100.0 * (after[0] - before[0]) / wall
        report["server_rss_mb"] = after[1] / 2**20
    return report
