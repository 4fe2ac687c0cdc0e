"""The live sessions of one server process: each participant's ``LiveParticipant``, held
by a lease in the database (``app.leases``) so that processes sharing the database never drive
one session twice; the ticker every session's timed moments share; and the threads that plan
aVI-TAMER's steps off the event loop."""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import threading
import time
from collections import deque
from collections.abc import Awaitable, Iterable
from concurrent.futures import ThreadPoolExecutor
from functools import partial
from typing import Any

from sqlalchemy.orm import Session

from agent.engine import StepTaken
from agent.timing import seconds_to_next_step
from app import leases
from app.collector import Pauses
from app.flow import LIVE_STAGES
from app.live.participant import LiveParticipant
from app.live.protocol import step_message
from app.live.recorder import Recorder
from app.live.runs import OpenedRun
from app.live.ticker import Ticker
from app.metrics import ServerMetrics
from app.settings import Settings

log = logging.getLogger(__name__)


def summary(values_ms: Iterable[float]) -> str:
    values = sorted(values_ms)
    if not values:
        return "0"
    p99 = values[min(len(values) - 1, int(len(values) * 0.99))]
    return (
        f"{len(values)}: p50 {values[len(values) // 2]:.1f} ms, p99 {p99:.1f} ms, "
        f"max {values[-1]:.1f} ms"
    )


PLANNER_NICENESS = 10


def yield_to_the_event_loop() -> None:
    """Run this planning thread at a lower priority than the event loop's (Linux schedules
    threads one by one): planning takes whatever CPU the loop leaves, and a busy planner never
    keeps the loop from a core when a step is due to be sent."""
    with contextlib.suppress(AttributeError, OSError):  # not on every platform
        os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), PLANNER_NICENESS)


class SessionManager:
    """All live participant sessions of this server process, each held by a lease in the
    database (``app.leases``) so that processes sharing the database never drive one
    session twice."""

    def __init__(
        self,
        settings: Settings,
        recorder: Recorder,
        seat: str | None = None,
        metrics: ServerMetrics | None = None,
    ) -> None:
        self.settings = settings
        self.recorder = recorder
        self.metrics = metrics or ServerMetrics()
        self.metrics.watch(self)
        self.seat = seat
        """Where this process listens (``leases.seat_of``), if it is a server process."""
        self.owner = leases.new_owner_id(seat)
        self.sessions: dict[int, LiveParticipant] = {}
        self.tasks: set[asyncio.Task[Any]] = set()
        self.renewal_task: asyncio.Task[None] | None = None
        self.ticker = Ticker()
        self.planners = ThreadPoolExecutor(
            settings.planner_threads, "planner", initializer=yield_to_the_event_loop
        )
        """Threads for heavy planning (its kernels release the GIL): every core serves."""
        self.step_s = settings.step_ms / 1000
        self.lead_s = min(settings.step_lead_ms / 1000, self.step_s / 2)
        """A step is chosen and committed this long before it is due."""
        self.pause_s = settings.episode_end_pause_ms / 1000
        """The pause after a move into the water or the pit (``agent.timing``)."""
        self.step_lateness_ms: deque[float] = deque(maxlen=100_000)
        """How late each recent step was sent against its schedule (for the operator)."""
        self.collector_pauses: Pauses | None = None
        """Garbage-collection pauses, where the server's collector policy is installed."""

    def seconds_to_next_step(self, shown: StepTaken | None) -> float:
        """How long the step ``shown`` stays on screen before the next is due."""
        reached_end = shown is not None and (shown.goal or shown.pit)
        return seconds_to_next_step(reached_end, self.step_s, self.pause_s)

    def step_message(self, step: StepTaken, phase: str) -> dict[str, Any]:
        return step_message(step, phase, self.step_s, self.pause_s)

    def spawn(self, coro: Awaitable[Any]) -> asyncio.Task[Any]:
        task = asyncio.ensure_future(coro)
        self.tasks.add(task)
        task.add_done_callback(self.tasks.discard)
        return task

    async def start(self) -> None:
        if self.seat is not None:
            taken = await self.recorder.write(
                partial(leases.take_over_seat, owner=self.owner, seat=self.seat)
            )
            if taken:
                log.info("took over %s sessions of this seat's previous process", taken)
        self.renewal_task = self.spawn(self._renew_leases())

    async def _acquire(self, participant_id: int) -> int | leases.LeaseHeldError:
        return await self.recorder.write(  # type: ignore[no-any-return]
            partial(
                leases.acquire,
                participant_id=participant_id,
                owner=self.owner,
                ttl=self.settings.lease_ttl_s,
                now=time.time(),
            )
        )

    async def hold(self, participant_id: int) -> bool:
        """Take (or keep) the participant's lease; False if another live process has it."""
        return not isinstance(await self._acquire(participant_id), leases.LeaseHeldError)

    async def let_go(self, participant_id: int) -> None:
        await self.recorder.write(
            partial(leases.release, owner=self.owner, participant_ids=[participant_id])
        )

    async def _renew_leases(self) -> None:
        """Renew the leases of connected sessions; drop any session whose lease was taken.
        A disconnected session's lease lapses, so its participant may resume anywhere."""
        while True:
            await asyncio.sleep(self.settings.lease_ttl_s / 3)
            connected = {pid for pid, s in self.sessions.items() if s.channel.ws is not None}
            try:
                owned = await self.recorder.write(
                    partial(
                        leases.renew,
                        owner=self.owner,
                        participant_ids=connected,
                        ttl=self.settings.lease_ttl_s,
                        now=time.time(),
                    )
                )
            except Exception:  # the database is away: keep driving, try again next time
                log.exception("renewing session leases failed")
                continue
            for pid in connected - owned:
                session = self.sessions.get(pid)
                if session is not None:
                    log.warning("participant %s was taken over by another process", pid)
                    await session.moved()

    def drop(self, session: LiveParticipant) -> None:
        """Forget a session another process now drives (nothing more is written for it)."""
        session.closed = True
        session.stepper.stop()
        if session.abandon_task is not None:
            session.abandon_task.cancel()
        self.forget(session)

    async def session_for(self, participant_id: int, token: str) -> LiveParticipant | None:
        """The participant's live session, opened or rebuilt; None outside live stages.
        Raises ``LeaseHeldError`` while another live process drives it. Taking the lease
        and opening the run are one transaction."""
        kept = self.sessions.get(participant_id)
        fresh = (
            None
            if kept is not None and not kept.closed
            else LiveParticipant(self, participant_id, token)
        )
        owner, ttl = self.owner, self.settings.lease_ttl_s

        def take_and_open(
            session: Session,
        ) -> tuple[int | leases.LeaseHeldError, tuple[str, OpenedRun | None] | None]:
            taken = leases.acquire(session, participant_id, owner, ttl, time.time())
            if isinstance(taken, leases.LeaseHeldError) or fresh is None:
                return taken, None
            return taken, fresh.open_in(session)

        taken, opened = await self.recorder.write(take_and_open)
        if isinstance(taken, leases.LeaseHeldError):
            stale = self.sessions.get(participant_id)
            if stale is not None:
                self.drop(stale)  # a stale copy: the session moved on elsewhere
            raise taken
        current = self.sessions.get(participant_id)
        if current is not None and not current.closed:
            return current  # kept, or opened by another connection meanwhile
        if fresh is None or opened is None:  # the kept copy closed meanwhile: open afresh
            return await self.session_for(participant_id, token)
        stage, run = opened
        if stage not in LIVE_STAGES:
            await self.let_go(participant_id)
            return None
        fresh.opened(run)
        self.sessions[participant_id] = fresh
        return fresh

    def forget(self, session: LiveParticipant) -> None:
        if self.sessions.get(session.participant_id) is session:
            del self.sessions[session.participant_id]

    def timing_summary(self) -> str | None:
        """Recent step lateness against the schedule and group-commit times, for the log."""
        if not self.step_lateness_ms:
            return None
        pauses = self.collector_pauses
        collections = f"; garbage collections: {pauses.summary()}" if pauses else ""
        return (
            f"step sends against schedule, last {summary(self.step_lateness_ms)}; "
            f"group commits, last {summary(self.recorder.commit_ms)}{collections}"
        )

    async def shutdown(self) -> None:
        """Stop every session's tasks and let this process's leases go, so that another
        process can take its participants over at once."""
        timing = self.timing_summary()
        if timing:
            log.info(timing)
        self.ticker.close()
        self.planners.shutdown(wait=False, cancel_futures=True)
        for task in list(self.tasks):
            task.cancel()
        for task in list(self.tasks):
            with contextlib.suppress(BaseException):
                await task
        with contextlib.suppress(Exception):
            await self.recorder.write(partial(leases.release, owner=self.owner))
