"""One participant's steps in practice and training: the step schedule's moments run as
entries in the manager's ticker (sends urgent, the rest not), each doing what its moment says.

``app.live.schedule`` decides when; here a due step is taken from the engine (aVI-TAMER's planning
on the manager's planning threads), committed, then sent; a step whose write fails is written
again with back-off; and the run's end is asked of the page and taken at the time it says it
stopped (presses sent before it have all arrived), or, if it does not answer within
``stop_wait_s``, at the latest time it reported.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

from agent.engine import StepTaken
from app.live.protocol import (
    ProtocolError,
    StoppedMsg,
    saving_message,
    server_error_message,
    server_message,
)
from app.live.recorder import Rows
from app.live.runs import OpenedRun, step_rows
from app.live.schedule import Choice, Do, Moment, ScheduleState, StepSchedule

if TYPE_CHECKING:
    from app.live.participant import LiveParticipant

log = logging.getLogger(__name__)

STEP_RETRY_FIRST_S, STEP_RETRY_MAX_S = 0.25, 5.0
"""A step whose write failed is written again after 0.25 s, then twice as long each time, at
most 5 s apart."""


@dataclass
class PendingStep:
    step: StepTaken
    rows: tuple[Rows, ...]
    committed: asyncio.Future[None]
    attempts: int = 1


class Stepper:
    """Takes, stores and sends one session's steps on its schedule."""

    def __init__(self, session: LiveParticipant) -> None:
        self.session = session
        manager = session.manager
        self.manager = manager
        self.schedule = StepSchedule(manager.step_s, manager.lead_s, manager.settings.stop_wait_s)
        self.pending_step: PendingStep | None = None
        """The step chosen and being committed, to be sent once it is."""
        self.planning: asyncio.Future[int] | None = None
        """A step's planning running on a planning thread (``_choose_step``)."""
        self.finish_task: asyncio.Task[None] | None = None

    @property
    def state(self) -> ScheduleState:
        return self.schedule.state

    def _run(self) -> OpenedRun:
        run = self.session.run
        assert run is not None
        return run

    def start(self) -> None:
        self._plan(self.schedule.start(time.monotonic(), self.session.pauses))

    def resumed(self) -> None:
        """The session runs again: the next step is due one interval after the resume."""
        session = self.session
        interval = self.manager.seconds_to_next_step(session.run.last_step if session.run else None)
        self._plan(self.schedule.resumed(time.monotonic(), session.pauses, interval))

    def stop(self) -> None:
        """No more steps, nor the end of the phase, from this schedule."""
        self.schedule.stop()
        self.pending_step = None
        if self.finish_task is not None:
            self.finish_task.cancel()

    def ended(self) -> None:
        """The run is closed."""
        self.schedule.ended()
        self.finish_task = None

    async def planned(self) -> None:
        """Wait for a step's planning in flight, before anything reads the learner's values."""
        while self.planning is not None:
            with contextlib.suppress(Exception):
                await asyncio.shield(self.planning)
            await asyncio.sleep(0)  # its done callback runs first and clears it

    def _plan(self, moment: Moment | None) -> None:
        if moment is None:
            return
        do = moment.do
        handler: Callable[[int], None] = (
            self._choose_step
            if do is Do.CHOOSE
            else self._send_step
            if do is Do.SEND
            else self._end_stepping
            if do is Do.END
            else self._stop_unconfirmed
        )
        self.manager.ticker.call_at(moment.at, handler, moment.generation, urgent=do is Do.SEND)

    def _choose_step(self, generation: int) -> None:
        if not self.schedule.current(generation):
            return
        session = self.session
        run = self._run()
        engine = run.engine
        verdict = self.schedule.choose(
            time.monotonic(),
            generation,
            paused=session.paused,
            pauses=session.pauses,
            # the page is not taking its messages, or the last step is still being planned
            busy=session.channel.backlog is not None or self.planning is not None,
            run_over=engine.end_reason is not None,
            interval=self.manager.seconds_to_next_step(run.last_step),
        )
        if verdict is Choice.LATER:
            self._plan(self.schedule.next_moment)
        if verdict is Choice.END:
            self._ask_to_stop(run)
        if verdict is not Choice.TAKE:
            return
        # A heavy planner (aVI-TAMER) plans on the manager's planning threads, off the event
        # loop. The step's ordinal is taken now, so the replay applies every press and report
        # that reaches the learner during the planning after this step, as it happened.
        off_loop = engine.plans_off_loop
        began = time.perf_counter()
        try:
            ordinal = run.take_ordinal()
            # the latest time the page vouched for: steps finish on it, never on a guess
            step = engine.step_due(engine.reported_clock, plan=not off_loop)
        except Exception as error:
            self._step_failed(error)
            return
        metrics = self.manager.metrics
        if not off_loop:
            metrics.planning.observe(time.perf_counter() - began)
            self._commit_step(generation, run, step, ordinal, None)
            return
        planning = asyncio.get_running_loop().run_in_executor(
            self.manager.planners, metrics.timed_planning(engine.run_pending_plan)
        )
        self.planning = planning
        planning.add_done_callback(
            lambda done: self._commit_step(generation, run, step, ordinal, done)
        )

    def _commit_step(
        self,
        generation: int,
        run: OpenedRun,
        step: StepTaken,
        ordinal: int,
        planning: asyncio.Future[int] | None,
    ) -> None:
        """Record a step the engine has taken (its planning done), then plan its send. A step
        taken is recorded even if the schedule was stopped while it was planned, unless the
        session was dropped meanwhile (another process drives it now: nothing more is written
        from here)."""
        if planning is not None:
            self.planning = None
            if planning.cancelled() or self.session.closed:  # shutting down, or dropped
                return
            error = planning.exception()
            if error is not None:
                self._step_failed(error)
                return
            step = replace(step, td_updates=planning.result())
        rows = step_rows(run.run_id, step, ordinal)
        try:
            committed = self.session.recorder.submit_rows(*rows)
        except Exception as error:
            self._step_failed(error)
            return
        run.last_step = step
        if not self.schedule.current(generation):
            return
        self.pending_step = PendingStep(step, rows, committed)
        self._plan(Moment(Do.SEND, self.schedule.next_due, generation))

    def _send_step(self, generation: int) -> None:
        if not self.schedule.current(generation) or self.pending_step is None:
            return
        pending = self.pending_step
        committed = pending.committed
        if not committed.done():  # the commit is late: send the step the moment it is in
            committed.add_done_callback(lambda _: self._send_step(generation))
            return
        if committed.cancelled():
            self._step_failed(asyncio.CancelledError())
            return
        if committed.exception() is not None:
            self._retry_step(generation, pending)
            return
        self.pending_step = None
        step = pending.step
        run = self._run()
        manager = self.manager
        now = time.monotonic()
        lateness = now - self.schedule.next_due
        manager.step_lateness_ms.append(lateness * 1000)
        manager.metrics.step_lateness.observe(lateness)
        self.session.channel.send_nowait(manager.step_message(step, run.phase))
        last = run.engine.end_reason is not None  # the last step gets its interval too
        pauses = self.session.pauses
        self._plan(self.schedule.sent(now, pauses, manager.seconds_to_next_step(step), last))

    # --- the end of the run -----------------------------------------------------------------
    def _end_stepping(self, generation: int) -> None:
        if self.schedule.end(time.monotonic(), generation):
            self._ask_to_stop(self._run())

    def _ask_to_stop(self, run: OpenedRun) -> None:
        self.session.channel.send_nowait(server_message("stop", phase=run.phase))
        self._plan(self.schedule.next_moment)  # the deadline for the page's answer

    def stopped(self, run: OpenedRun | None, message: StoppedMsg) -> None:
        """The page says it stopped at ``message.t``: every press it sent before has arrived
        (they precede this message), so the run ends for credit then."""
        if run is not None and run is not self.session.run:
            return  # a repeated confirmation for a run that has ended
        engine = run.engine if run is not None else None
        last_sent = self.pending_step is None and self.planning is None
        if engine is None or not engine.learns or engine.end_reason is None or not last_sent:
            raise ProtocolError("out-of-phase", "the run has not been asked to stop")
        if engine.ended or not self.schedule.stopped(run_over=True):
            return  # a repeated answer (resent after a reconnection)
        reported = engine.reported_clock
        end = message.t if reported is None else max(message.t, reported)
        self.finish_task = self.manager.spawn(self._finish_stepping(end, confirmed=True))

    def _stop_unconfirmed(self, generation: int) -> None:
        if self.schedule.give_up_waiting(generation):
            end = self._run().engine.reported_clock
            self.finish_task = self.manager.spawn(self._finish_stepping(end, confirmed=False))

    async def _finish_stepping(self, end_time: float | None, *, confirmed: bool) -> None:
        reason = self._run().engine.end_reason
        assert reason is not None
        try:
            if not confirmed:
                await self.session.event("stop-unconfirmed", end_time)
            await self.session.finish_phase(reason, end_time)
        except asyncio.CancelledError:
            raise
        except Exception as error:
            self._step_failed(error)

    # --- failures ---------------------------------------------------------------------------
    # A step the database could not take is kept and written again, with back-off, until it
    # is: the participant is told that saving is slow, and the run goes on from that step
    # (the engine has taken it; what is stored must say so before the page sees it).
    def _retry_step(self, generation: int, pending: PendingStep) -> None:
        log.warning(
            "writing step %s of participant %s failed (attempt %s); retrying",
            pending.step.step,
            self.session.participant_id,
            pending.attempts,
            exc_info=pending.committed.exception(),
        )
        self.manager.metrics.write_retries.labels(kind="step").inc()
        if pending.attempts == 1:
            self.session.channel.send_nowait(saving_message())
        delay = min(STEP_RETRY_FIRST_S * 2 ** (pending.attempts - 1), STEP_RETRY_MAX_S)
        self.manager.ticker.call_at(time.monotonic() + delay, self._write_step_again, generation)

    def _write_step_again(self, generation: int) -> None:
        pending = self.pending_step
        if not self.schedule.current(generation) or pending is None:
            return
        pending.attempts += 1
        pending.committed = self.session.recorder.submit_rows(*pending.rows)
        pending.committed.add_done_callback(lambda _: self._send_step(generation))

    def _step_failed(self, error: BaseException) -> None:
        """A step could not be taken or stored: say so; this schedule takes no more steps."""
        self.schedule.halt()
        log.error("step loop of participant %s failed", self.session.participant_id, exc_info=error)
        self.session.channel.send_nowait(server_error_message())
