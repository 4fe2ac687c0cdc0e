"""``kermitbot loadtest``: many participants over real websockets, from several processes.

Each simulated participant enters by the recruitment link, consents, drives the control
period and then answers every step (a "shown" report, and a key press on some steps) for
the test's duration. Participants arrive over a ramp (as a study fills, not all in one
second); timing is measured once all have arrived and settled. Measured at the participants'
end, on loopback: the error of each step interval against the server's step period, both as
received and as sent (from the server's ``server_time`` stamp, which leaves out the load
generator's own scheduling delay), the time from a key press to its
acknowledgement (the server acknowledges only after the press is committed), and presses
lost (never acknowledged) or duplicated (acknowledged twice). With ``--server-pid``, the
server's CPU time and resident memory are read from /proc.

Given several server URLs (processes sharing one database), each participant keeps to one
of them, chosen by a hash of its name, as a reverse proxy hashing the participant's token
would route it (``docs/deployment.md``).
"""

from __future__ import annotations

import asyncio
import gc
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
import orjson
import uvloop
import websockets

from agent.gridworld import ACTIONS, optimal_actions
from agent.timing import seconds_to_next_step
from kermitbot.clients import protocol as client

PRESS_PROBABILITY = 0.4


def _text(message: dict[str, Any]) -> str:
    """A JSON text frame (orjson: the generator's own CPU time competes with the server's)."""
    return orjson.dumps(message).decode()


@dataclass
class Measurements:
    intervals_ms: list[float] = field(default_factory=list)
    """As received by the load generator (its own scheduling delay included)."""
    sent_intervals_ms: list[float] = field(default_factory=list)
    """As sent by the server (its ``server_time`` stamps)."""
    cpu_s: float = 0.0
    ack_ms: list[float] = field(default_factory=list)
    sent: int = 0
    acked: int = 0
    duplicates: int = 0
    failures: list[str] = field(default_factory=list)
    step_ms: float = 800.0
    training_when_measured: int = 0
    """Participants whose training had begun when the measurement window opened."""

    def merge(self, other: Measurements) -> None:
        self.intervals_ms += other.intervals_ms
        self.sent_intervals_ms += other.sent_intervals_ms
        self.cpu_s += other.cpu_s
        self.ack_ms += other.ack_ms
        self.sent += other.sent
        self.acked += other.acked
        self.duplicates += other.duplicates
        self.failures += other.failures
        self.step_ms = other.step_ms
        self.training_when_measured += other.training_when_measured


@dataclass(frozen=True)
class Window:
    """Monotonic times (shared by all processes on Linux): participants arrive from ``start``
    over ``ramp_s``; timing is measured from ``measure_from`` (once all have arrived) to
    ``until``. Presses lost or duplicated count over the whole test.

    The two ends live in memory shared with the coordinating process, which may open the
    window only once every participant is in training; until it does, both are infinite."""

    start: float
    ramp_s: float

    @property
    def measure_from(self) -> float:
        return float(_shared.ends[0])

    @property
    def until(self) -> float:
        return float(_shared.ends[1])


@dataclass
class _Shared:
    ends: Any = None
    """``RawArray('d', 2)``: the measurement window's monotonic start and end."""
    in_training: Any = None
    """``Value('i')``: participants whose training has begun."""


_shared = _Shared()


def _share(ends: Any, in_training: Any) -> None:
    """Pool initializer: shared memory reaches worker processes only as they start."""
    _shared.ends, _shared.in_training = ends, in_training


async def participant(
    bases: list[str], slug: str, name: str, window: Window, out: Measurements
) -> None:
    base = bases[zlib.crc32(name.encode()) % len(bases)]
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
    timed: dict[int, bool] = {}  # whether a press's acknowledgement time is measured
    acked: set[int] = set()
    seq = 0
    last_step_at: float | None = None
    last_sent_at: float | None = None
    expected_ms = 0.0  # the interval the last step was due to last (longer after the water)
    in_training = False
    window_s = guard_s = 0.0
    loop = asyncio.get_running_loop()
    reports: set[asyncio.Task[None]] = set()

    def report_shown(report: dict[str, Any]) -> None:
        # as the page does: once the step's credit window has passed, with the clock
        report["clock"] = time.time() - guard_s
        job = asyncio.ensure_future(ws.send(_text(report)))
        reports.add(job)
        job.add_done_callback(reports.discard)

    async with websockets.connect(url, max_size=2**20, open_timeout=60, compression=None) as ws:
        task = None
        while time.monotonic() < window.until:
            # woken at least once a second, to see the window's end once it is set
            wait = min(1.0, max(0.01, window.until - time.monotonic()))
            try:
                raw = await asyncio.wait_for(ws.recv(), timeout=wait)
            except TimeoutError:
                continue
            now = time.monotonic()
            message = orjson.loads(raw)
            kind = message["type"]
            if kind == "hello":
                out.step_ms = float(message["step_ms"])
                window_s = (message["credit_window_ms"] or 0) / 1000
                guard_s = message["clock_guard_ms"] / 1000
                task = client.task_shown(message["map"])
                await ws.send(_text(client.ready()))
                last_step_at = last_sent_at = None
                if message["phase"] == "control":
                    await move(ws, task, message["position"])
            elif kind == "step" and message["phase"] == "control" and task is not None:
                cell = list(task.cells[task.start]) if message["goal"] else message["cell"]
                if message["goals"] < 2:
                    await move(ws, task, cell)
            elif kind == "step":
                if not in_training and message["phase"] == "training":
                    in_training = True
                    with _shared.in_training.get_lock():
                        _shared.in_training.value += 1
                    if now <= window.measure_from:
                        out.training_when_measured += 1
                measured = last_step_at is not None and last_step_at >= window.measure_from
                if measured and last_step_at is not None and last_sent_at is not None:
                    out.intervals_ms.append((now - last_step_at) * 1000 - expected_ms)
                    sent = (message["server_time"] - last_sent_at) * 1000 - expected_ms
                    out.sent_intervals_ms.append(sent)
                last_step_at, last_sent_at = now, message["server_time"]
                reached_end = bool(message["goal"] or message["pit"])
                expected_ms = 1000 * seconds_to_next_step(reached_end, out.step_ms / 1000)
                t = time.time()
                report = client.shown(message["step"], t, message["phase"])
                loop.call_later(
                    client.shown_report_at(t, window_s, guard_s) - t, report_shown, report
                )
                if rng.random() < PRESS_PROBABILITY:
                    seq += 1
                    pending[seq] = time.monotonic()
                    timed[seq] = pending[seq] >= window.measure_from
                    press = client.press(seq, 1, t + 0.3, message["step"], message["phase"])
                    await ws.send(_text(press))
                    out.sent += 1
            elif kind == "stop":
                await ws.send(_text(client.stopped(time.time(), message["phase"])))
            elif kind == "ack" and "seq" in message:
                number = message["seq"]
                if number in acked:
                    out.duplicates += 1
                elif number in pending:
                    if timed[number]:
                        out.ack_ms.append((now - pending[number]) * 1000)
                    del pending[number]
                    acked.add(number)
                    out.acked += 1
        # give the last presses time to be acknowledged (an overloaded server is slow, and a
        # press acknowledged late is stored all the same: only one never acknowledged is lost)
        settle = time.monotonic() + 10.0
        while pending and time.monotonic() < settle:
            try:
                message = orjson.loads(
                    await asyncio.wait_for(ws.recv(), timeout=settle - time.monotonic())
                )
            except TimeoutError:
                break
            number = message.get("seq") if message["type"] == "ack" else None
            if number in pending:
                if timed[number]:
                    out.ack_ms.append((time.monotonic() - pending[number]) * 1000)
                del pending[number]
                out.acked += 1


async def move(ws: Any, task: Any, cell: list[int]) -> None:
    best = optimal_actions(task)[task.state_of(tuple(cell))]
    if best:
        await ws.send(_text(client.move(ACTIONS[best[0]])))


def worker(args: tuple[list[str], str, list[str], Window, int, int]) -> Measurements:
    bases, slug, names, window, offset, stride = args
    out = Measurements()
    count = len(names) * stride

    async def main() -> None:
        async def one(i: int, name: str) -> None:
            # participant i·stride + offset of all arrives at its share of the ramp
            await asyncio.sleep(window.start + window.ramp_s * i / count - time.monotonic())
            try:
                await participant(bases, slug, name, window, out)
            except Exception as error:  # counted, so one failure does not end the test
                out.failures.append(f"{name}: {type(error).__name__}: {error}")

        async def cpu_in_window() -> None:
            while (wait := window.measure_from - time.monotonic()) == float("inf"):
                await asyncio.sleep(0.05)
            await asyncio.sleep(wait)
            began = time.process_time()
            await asyncio.sleep(window.until - time.monotonic())
            out.cpu_s = time.process_time() - began

        await asyncio.gather(
            cpu_in_window(), *(one(i * stride + offset, n) for i, n in enumerate(names))
        )

    # The generator must not add pauses of its own to what it measures: no cyclic garbage
    # collection in this short-lived process (its memory is freed when it exits).
    gc.collect()
    gc.disable()
    with asyncio.Runner(loop_factory=uvloop.new_event_loop) as runner:
        runner.run(main())
    return out


def server_usage(pid: int) -> tuple[float, int]:
    """(CPU seconds used so far, resident memory in bytes) of a local process."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    ticks = int(fields[11]) + int(fields[12])
    rss_pages = int(Path(f"/proc/{pid}/statm").read_text().split()[1])
    return ticks / os.sysconf("SC_CLK_TCK"), rss_pages * os.sysconf("SC_PAGE_SIZE")


def machine_cpu() -> tuple[int, int]:
    """(all CPU ticks, ticks stolen by the hypervisor) of this machine so far (/proc/stat):
    on a shared virtual machine the stolen share is CPU the server never got."""
    fields = [int(v) for v in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]]
    return sum(fields[:8]), fields[7]


def run_loadtest(
    bases: list[str],
    slug: str,
    participants: int,
    duration: float,
    processes: int,
    server_pids: list[int],
    run_id: str,
    ramp_s: float | None = None,
    settle_s: float = 10.0,
    wait_for_training_s: float = 0.0,
) -> dict[str, Any]:
    """Participants arrive over ``ramp_s`` (default 20 a second, at most 60 s); timing is
    measured for ``duration`` seconds from ``settle_s`` after the last has arrived (time for
    the control period and the 5-step practice the benchmark sets), or, with
    ``wait_for_training_s``, from when every participant is in training, waited for that
    much longer at most (a slow machine's participants take longer over practice)."""
    names = [f"load-{run_id}-{i}" for i in range(participants)]
    processes = max(1, min(processes, participants))
    ramp = ramp_s if ramp_s is not None else min(60.0, participants / 20)
    context = multiprocessing.get_context("spawn")
    ends = context.RawArray("d", [float("inf"), float("inf")])
    in_training = context.Value("i", 0)
    start = time.monotonic() + 3.0  # time for the worker processes to start
    window = Window(start, ramp)
    with context.Pool(processes, initializer=_share, initargs=(ends, in_training)) as pool:
        pending = pool.map_async(
            worker,
            [(bases, slug, names[i::processes], window, i, processes) for i in range(processes)],
        )
        settled = start + ramp + settle_s
        time.sleep(max(0.0, settled - time.monotonic()))
        give_up = settled + wait_for_training_s
        while in_training.value < participants and time.monotonic() < give_up:
            time.sleep(0.05)
        measure_from = max(settled, time.monotonic())
        ends[1] = measure_from + duration  # the end first: a window is never open-ended
        ends[0] = measure_from
        _share(ends, in_training)
        time.sleep(max(0.0, window.measure_from - time.monotonic()))
        before = [server_usage(pid) for pid in server_pids]
        machine_before = machine_cpu()
        time.sleep(max(0.0, window.until - time.monotonic()))
        after = [server_usage(pid) for pid in server_pids]
        machine_after = machine_cpu()
        parts = pending.get()
    wall = window.until - window.measure_from
    total = Measurements()
    for part in parts:
        total.merge(part)
    errors = np.abs(np.array(total.intervals_ms)) if total.intervals_ms else np.zeros(1)
    sent = np.abs(np.array(total.sent_intervals_ms)) if total.sent_intervals_ms else np.zeros(1)
    acks = np.array(total.ack_ms) if total.ack_ms else np.zeros(1)
    report: dict[str, Any] = {
        "participants": participants,
        "duration_s": duration,
        "ramp_s": ramp,
        "window": [window.measure_from, window.until],
        "step_ms": total.step_ms,
        "step_intervals": len(total.intervals_ms),
        "step_interval_error_ms": {
            "p50": float(np.percentile(errors, 50)),
            "p99": float(np.percentile(errors, 99)),
            "max": float(errors.max()),
        },
        "sent_interval_error_ms": {
            "p50": float(np.percentile(sent, 50)),
            "p99": float(np.percentile(sent, 99)),
            "max": float(sent.max()),
        },
        "load_generator_cpu_percent": 100.0 * total.cpu_s / wall,
        "stolen_cpu_percent": 100.0
        * (machine_after[1] - machine_before[1])
        / max(1, machine_after[0] - machine_before[0]),
        "press_to_commit_ms": {
            "p50": float(np.percentile(acks, 50)),
            "p99": float(np.percentile(acks, 99)),
        },
        "training_when_measured": total.training_when_measured,
        "presses_sent": total.sent,
        "presses_lost": total.sent - total.acked,
        "presses_duplicated": total.duplicates,
        "failures": total.failures[:10],
        "failed_participants": len(total.failures),
    }
    if server_pids:
        cpu = sum(a[0] - b[0] for a, b in zip(after, before, strict=True))
        report["server_processes"] = len(server_pids)
        report["server_cpu_percent"] = 100.0 * cpu / wall
        # each interval measured is one step sent: the server's whole CPU cost per step
        report["server_cpu_us_per_step"] = 1e6 * cpu / max(1, len(total.intervals_ms))
        report["server_rss_mb"] = sum(a[1] for a in after) / 2**20
    return report
