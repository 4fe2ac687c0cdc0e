"""What one live step must cost the server at least: its messages, its share of a commit, its
planning. Each part is measured bare, without the study server's logic around it.

* **messages**: a server process that does nothing but a live step's traffic. Every
  connection gets a ``step`` message (a real one's size) every step period, staggered; the
  client answers each with one report 420 ms later (a ``shown`` report carrying the clock, as
  the page does), or with two (a ``shown`` report at once and a ``clock`` report 420 ms
  later, as protocol 2's page did), or not at all. The server parses each report's JSON and
  encodes each step's. CPU time of the server process (``/proc``) over the measured seconds,
  per step sent, for
  ``--stack``: ``uvicorn`` (the study server's stack: uvicorn, httptools, uvloop, the
  websockets implementation of ``--ws``), or ``raw`` (newline-delimited JSON over plain TCP on
  uvloop: the event loop's own floor, no websocket framing); each with 1, 2 and no reports
  a step.
* **commit**: a step's rows (one ``steps`` row, and a ``credits`` row) written to a fresh
  SQLite file of the study's schema with its pragmas, by ``executemany`` on the DB-API
  cursor in groups of ``--group`` steps, a commit per group (what the recorder's group commit
  does at 1,000 participants: about 25 steps every 20 ms).
* **planning**: one VI-TAMER step's sweeps (40 on Loop-Maze), the compiled kernel alone,
  and a whole engine step (learner, credit, Ĥ update) with its Python around it.
* **wake-ups**: a uvloop event loop that only wakes for a timer every 1 ms and every 4 ms,
  CPU per wake-up: what going idle and waking again costs on this machine, before any work.

Run: ``python benchmarks/floor.py [--participants 1000] [--seconds 20] [--stack uvicorn raw]
[--ws websockets-sansio websockets]`` (``--ws``: any websocket implementation uvicorn has
installed). The load generator runs in its own process on the same 2 cores; only the
server's CPU time is counted.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import multiprocessing
import os
import sqlite3
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np

STEP_S = 0.8
CLOCK_AFTER_S = 0.42
STEP_MESSAGE: dict[str, Any] = {
    "type": "step",
    "v": 3,
    "phase": "training",
    "step": 123,
    "prev": [3, 2],
    "cell": [4, 2],
    "action": 3,
    "episode": 4,
    "goal": False,
    "pit": False,
    "goals": 4,
    "steps_left": 327,
    "start_drawn_after_ms": None,
    "server_time": 1766300000.123456,
    "acks": [{"shown": 122, "phase": "training"}],
}
"""The size and shape of a live step message (docs/protocol.md)."""


def process_cpu_s(pid: int) -> np.ndarray:
    """(user, system) CPU seconds of a process so far."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return np.array([int(fields[11]), int(fields[12])]) / os.sysconf("SC_CLK_TCK")


# --- the bare servers ---------------------------------------------------------------------
SENT = multiprocessing.RawValue("q", 0)


async def step_sender(send: Any, started: float) -> None:
    """A step every period from ``started``, drift-free, as the study server schedules."""
    loop = asyncio.get_running_loop()
    due = started
    while True:
        due += STEP_S
        await asyncio.sleep(max(0.0, due - loop.time()))
        message = {**STEP_MESSAGE, "server_time": time.time()}
        await send(json.dumps(message))
        SENT.value += 1


async def asgi_app(scope: dict[str, Any], receive: Any, send: Any) -> None:
    if scope["type"] == "lifespan":
        while (await receive())["type"] != "lifespan.shutdown":
            await send({"type": "lifespan.startup.complete"})
        await send({"type": "lifespan.shutdown.complete"})
        return
    await receive()  # websocket.connect
    await send({"type": "websocket.accept"})

    async def send_text(text: str) -> None:
        await send({"type": "websocket.send", "text": text})

    sender = asyncio.create_task(step_sender(send_text, asyncio.get_running_loop().time()))
    try:
        while True:
            message = await receive()
            if message["type"] == "websocket.disconnect":
                return
            json.loads(message["text"])
    finally:
        sender.cancel()


def serve_uvicorn(port: int, ws: str) -> None:
    import uvicorn

    uvicorn.run(
        asgi_app,
        host="127.0.0.1",
        port=port,
        ws=ws,
        ws_per_message_deflate=False,
        log_level="warning",
    )


class RawServerProtocol(asyncio.Protocol):
    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport: Any = transport  # uvloop's, not an asyncio.Transport subclass
        self.buffer = b""

        async def send(text: str) -> None:
            self.transport.write(text.encode() + b"\n")

        loop = asyncio.get_running_loop()
        self.sender = asyncio.create_task(step_sender(send, loop.time()))

    def data_received(self, data: bytes) -> None:
        *lines, self.buffer = (self.buffer + data).split(b"\n")
        for line in lines:
            json.loads(line)

    def connection_lost(self, exc: Exception | None) -> None:
        self.sender.cancel()


def serve_raw(port: int) -> None:
    import uvloop

    async def main() -> None:
        server = await asyncio.get_running_loop().create_server(
            RawServerProtocol, "127.0.0.1", port
        )
        await server.serve_forever()

    uvloop.run(main())


# --- the load generator -------------------------------------------------------------------
async def participant(stack: str, port: int, stop_at: float, reports: int) -> None:
    import websockets

    loop = asyncio.get_running_loop()
    pending: set[asyncio.Task[None]] = set()

    def keep(task: asyncio.Task[None]) -> None:
        pending.add(task)
        task.add_done_callback(pending.discard)

    def make_reports(step: dict[str, Any]) -> tuple[str | None, str]:
        """(what is sent at once, what is sent CLOCK_AFTER_S later)."""
        t = time.time()
        shown = {"type": "shown", "v": 3, "step": step["step"], "t": t, "phase": "training"}
        clock_t = t + CLOCK_AFTER_S - 0.02
        if reports == 1:
            return None, json.dumps({**shown, "clock": clock_t})
        clock = {"type": "clock", "v": 3, "t": clock_t, "phase": "training"}
        return json.dumps(shown), json.dumps(clock)

    if stack == "raw":
        reader, writer = await asyncio.open_connection("127.0.0.1", port)

        async def send_line(text: str) -> None:
            writer.write(text.encode() + b"\n")

        async def later(text: str) -> None:
            await asyncio.sleep(CLOCK_AFTER_S)
            if not writer.is_closing():
                await send_line(text)

        while loop.time() < stop_at:
            now, after = make_reports(json.loads(await reader.readline()))
            if reports:
                if now is not None:
                    await send_line(now)
                keep(loop.create_task(later(after)))
        writer.close()
        return
    async with websockets.connect(f"ws://127.0.0.1:{port}/", compression=None) as socket:

        async def later_ws(text: str) -> None:
            await asyncio.sleep(CLOCK_AFTER_S)
            with contextlib.suppress(websockets.ConnectionClosed):  # the run's end
                await socket.send(text)

        while loop.time() < stop_at:
            now, after = make_reports(json.loads(await socket.recv()))
            if reports:
                if now is not None:
                    await socket.send(now)
                keep(loop.create_task(later_ws(after)))


def load_generator(stack: str, port: int, participants: int, seconds: float, reports: int) -> None:
    import uvloop

    async def main() -> None:
        loop = asyncio.get_running_loop()
        stop_at = loop.time() + seconds
        tasks = []
        for _ in range(participants):  # arrivals spread over one step period: staggered steps
            tasks.append(loop.create_task(participant(stack, port, stop_at, reports)))
            await asyncio.sleep(STEP_S / participants)
        await asyncio.gather(*tasks, return_exceptions=True)

    uvloop.run(main())


def wait_for_port(port: int, timeout: float = 20.0) -> None:
    import socket

    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        with socket.socket() as probe:
            if probe.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.05)
    raise RuntimeError(f"no server on port {port}")


def messages_floor(
    stack: str, ws: str, participants: int, seconds: float, settle: float, reports: int
) -> np.ndarray:
    """(user, system) server CPU µs per step sent."""
    from kermitbot.harness.live_server import free_port

    port = free_port()
    context = multiprocessing.get_context("fork")
    target = serve_raw if stack == "raw" else serve_uvicorn
    server = context.Process(target=target, args=(port,) if stack == "raw" else (port, ws))
    server.start()
    try:
        wait_for_port(port)
        assert server.pid is not None
        client = context.Process(
            target=load_generator,
            args=(stack, port, participants, settle + seconds + STEP_S, reports),
        )
        client.start()
        time.sleep(STEP_S + settle)
        cpu, sent = process_cpu_s(server.pid), SENT.value
        time.sleep(seconds)
        cpu, sent = process_cpu_s(server.pid) - cpu, SENT.value - sent
        client.join()
    finally:
        server.terminate()
        server.join()
    result: np.ndarray = 1e6 * cpu / max(sent, 1)
    return result


# --- commit and planning ------------------------------------------------------------------
def commit_floor(steps: int, group: int) -> float:
    """CPU µs per step for its rows, written by executemany in groups, a commit a group."""
    from sqlalchemy import insert
    from sqlalchemy.dialects import sqlite

    from kermitbot.study.database import upgrade_schema
    from kermitbot.study.models import Credit, Step

    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "floor.db"
        upgrade_schema(f"sqlite:///{path}")
        connection = sqlite3.connect(path)
        connection.execute("PRAGMA journal_mode=WAL")
        connection.execute("PRAGMA synchronous=NORMAL")
        dialect = sqlite.dialect(paramstyle="qmark")
        step_columns = [c.name for c in Step.__table__.columns if c.name != "id"]
        credit_columns = [c.name for c in Credit.__table__.columns if c.name != "id"]
        step_sql = str(insert(Step).compile(dialect=dialect, column_keys=step_columns))
        credit_sql = str(insert(Credit).compile(dialect=dialect, column_keys=credit_columns))
        credit_row = {c: 1 for c in credit_columns}
        began = time.process_time()
        for start in range(0, steps, group):
            rows = []
            for i in range(start, min(steps, start + group)):
                row: dict[str, float] = dict.fromkeys(step_columns, 0)
                row.update(run_id=1, index=i, server_time=time.time(), participant_now=i * 0.8)
                rows.append(tuple(row[c] for c in step_columns))
            connection.executemany(step_sql, rows)
            connection.executemany(
                credit_sql, [tuple(credit_row[c] for c in credit_columns)] * len(rows)
            )
            connection.commit()
        spent = time.process_time() - began
        connection.close()
    return 1e6 * spent / steps


def planning_floor(steps: int) -> tuple[float, float]:
    """(µs of one step's 40 sweeps in the kernel, µs of a whole engine step with a press)."""
    from agent.engine import LearnerEngine, RunSpec
    from agent.planners.kernels import value_iteration_sweeps, warm_up
    from agent.planners.value_iteration import sweep_order

    warm_up()
    engine = LearnerEngine(RunSpec(), 0)
    task = engine.task
    order = sweep_order(task, "columns")
    H = np.random.default_rng(0).normal(size=(task.n_states, 4))
    V = np.zeros(task.n_states)
    began = time.process_time()
    for _ in range(steps):
        value_iteration_sweeps(V, H, task.model_next, task.absorbing, 0.99, 40, order)
    kernel = time.process_time() - began
    now = 0.0
    began = time.process_time()
    for i in range(steps):
        step = engine.step_due(now).step
        engine.shown(step, now + 0.01)
        if i % 3 == 0:
            engine.press(i, 1.0, now + 0.3, step)
        now += STEP_S
        if engine.end_reason is not None:
            engine = LearnerEngine(RunSpec(), i)
    whole = time.process_time() - began
    return 1e6 * kernel / steps, 1e6 * whole / steps


def wakeup_floor(delay_s: float, seconds: float = 3.0) -> tuple[float, float]:
    """(wake-ups a second, CPU µs each) of a uvloop event loop that does nothing but wake
    for a timer every ``delay_s``: what going idle and waking again costs, before any work."""
    import uvloop

    async def run() -> tuple[float, float]:
        loop = asyncio.get_running_loop()
        wakes = 0

        def again() -> None:
            nonlocal wakes
            wakes += 1
            loop.call_later(delay_s, again)

        again()
        began, cpu = time.monotonic(), time.process_time()
        await asyncio.sleep(seconds)
        spent, elapsed = time.process_time() - cpu, time.monotonic() - began
        return wakes / elapsed, 1e6 * spent / max(wakes, 1)

    return uvloop.run(run())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--participants", type=int, default=1000)
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--settle", type=float, default=5.0)
    parser.add_argument("--stack", nargs="+", default=["uvicorn", "raw"])
    parser.add_argument("--ws", nargs="+", default=["websockets-sansio"])
    parser.add_argument("--group", type=int, default=25)
    args = parser.parse_args()
    kernel, whole = planning_floor(20_000)
    print(f"planning: 40 sweeps in the kernel {kernel:6.1f} µs; an engine step {whole:6.1f} µs")
    commit = commit_floor(50_000, args.group)
    print(f"commit: a step's rows, {args.group} steps a commit: {commit:6.1f} µs")
    for delay_ms in (1.0, 4.0):
        wakes, us = wakeup_floor(delay_ms / 1000)
        print(
            f"wake-ups: the event loop idle between timers {delay_ms:.0f} ms apart:"
            f" {us:6.1f} µs of CPU a wake-up ({wakes:.0f} a second)"
        )
    for stack in args.stack:
        for ws in args.ws if stack == "uvicorn" else ["-"]:
            label = f"{stack} ({ws})" if stack == "uvicorn" else "raw TCP, uvloop"
            for reports in (1, 2, 0):
                user, system = messages_floor(
                    stack, ws, args.participants, args.seconds, args.settle, reports
                )
                what = f"1 sent, {reports or 'none'} received"
                print(
                    f"messages: {label}, {args.participants} participants, {what}:"
                    f" {user + system:6.1f} µs of server CPU a step"
                    f" ({user:.1f} user, {system:.1f} system)"
                )


if __name__ == "__main__":
    main()
