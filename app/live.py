"""The live driver: the wall clock and the participant's websocket drive the session engine.

One ``ParticipantSession`` per participant in a live stage (control, practice, training),
kept by the ``SessionManager`` across reconnects. Practice and training step on a drift-free
schedule (each step due one period after the last, longer after the water: ``agent.timing``),
paused while the socket is gone or the page hidden, and resumed at the same step with the same
agent. A step is committed before it is sent, a press before it is acknowledged. Every
session's timed moments are entries in the manager's one ``Ticker`` (``app.ticker``), run as
callbacks, not coroutines sleeping per session. aVI-TAMER's planning runs on the manager's
planning threads (``Learner.act(plan=False)``), and a step is recorded once it is planned.

The parts: the page's channel (``app.sending``), the step schedule (``app.schedule``, when to
choose, send and end), the sessions of the process (``app.manager``); here, the messages'
handlers, the run's lifecycle (open, close, abandon, move) and the wiring between them.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, replace
from functools import partial
from typing import TYPE_CHECKING, Any

from fastapi import WebSocket
from sqlalchemy.orm import Session

from agent.engine import StepTaken
from agent.gridworld import ACTIONS
from agent.timing import timing_record
from app.db.models import Participant
from app.flow import LIVE_STAGES, event_rows, record_event, release_assignment
from app.protocol import (
    CLOCK_GUARD_S,
    ClockMsg,
    CloseCode,
    FeedbackMsg,
    MoveMsg,
    PingMsg,
    ProtocolError,
    Ready,
    ShownMsg,
    StoppedMsg,
    VisibilityMsg,
    grid_description,
    server_message,
)
from app.recorder import Recorder, Rows
from app.runs import OpenedRun, close_run, feedback_rows, open_run, shown_rows, step_rows
from app.schedule import Choice, Do, Moment, ScheduleState, StepSchedule
from app.sending import PageChannel
from app.settings import Settings

if TYPE_CHECKING:
    from app.manager import SessionManager

STEP_RETRY_FIRST_S, STEP_RETRY_MAX_S = 0.25, 5.0
"""A step whose write failed is written again after 0.25 s, then twice as long each time, at
most 5 s apart."""


@dataclass
class PendingStep:
    step: StepTaken
    rows: tuple[Rows, ...]
    committed: asyncio.Future[None]
    attempts: int = 1


log = logging.getLogger(__name__)

NOT_STARTED, DISCONNECTED, HIDDEN = "not-started", "disconnected", "hidden"


class ParticipantSession:
    def __init__(self, manager: SessionManager, participant_id: int, token: str) -> None:
        self.manager = manager
        self.participant_id = participant_id
        self.token = token
        self.run: OpenedRun | None = None
        self.ended_runs: dict[str, OpenedRun] = {}  # late reports still land in their own run
        self.pause_reasons: set[str] = {NOT_STARTED, DISCONNECTED}
        self.pauses = 0  # how many times the session was paused, ever
        self.abandon_task: asyncio.Task[None] | None = None
        self.lock = asyncio.Lock()
        self.closed = False
        self.rtt_ms: float | None = None
        self.channel = PageChannel(participant_id, manager.spawn, manager.ticker, manager.step_s)
        """The socket to the page, when there is one, and what waits to be sent on it."""
        self.schedule = StepSchedule(manager.step_s, manager.lead_s, manager.settings.stop_wait_s)
        self.pending_step: PendingStep | None = None
        """The step chosen and being committed, to be sent once it is."""
        self.planning: asyncio.Future[int] | None = None
        """A step's planning running on a planning thread (``_choose_step``)."""
        self.finish_task: asyncio.Task[None] | None = None

    @property
    def settings(self) -> Settings:
        return self.manager.settings

    @property
    def recorder(self) -> Recorder:
        return self.manager.recorder

    @property
    def phase(self) -> str:
        return self.run.phase if self.run else "none"

    def _ordinal(self, run: OpenedRun | None = None) -> int:
        run = run or self.run
        assert run is not None
        value = run.next_ordinal
        run.next_ordinal += 1
        return value

    def run_for(self, phase: str | None) -> OpenedRun | None:
        """The run a message is about: the current one, or an earlier phase's."""
        if phase is None or (self.run is not None and phase == self.run.phase):
            return self.run
        return self.ended_runs.get(phase)

    async def event(self, kind: str, t: float | None = None, **detail: Any) -> None:
        """Record a connection event. Events go in the hot-path lane, in the order they
        happen; their order against the stage and run events of phase changes (the ops
        lane) is their ``server_time``, stamped here."""
        run_id = self.run.run_id if self.run else None
        await self.recorder.write_rows(
            *event_rows(self.participant_id, kind, run_id=run_id, participant_time=t, detail=detail)
        )

    # --- opening phases -------------------------------------------------------------------
    def open_in(
        self, session: Session, *, stage_just_begun: bool = False
    ) -> tuple[str, OpenedRun | None]:
        """In a transaction: the participant's stage, and its run opened (or rebuilt) if the
        stage is live. Part of the op that takes the lease or closes the last phase's run, so
        that a connection or a phase change is one transaction."""
        participant = session.get(Participant, self.participant_id)
        assert participant is not None
        if participant.stage not in LIVE_STAGES:
            return participant.stage, None
        return participant.stage, open_run(
            session,
            participant,
            self.settings.control_goals,
            self.settings.practice_steps,
            timing_record(self.manager.step_s, self.manager.pause_s),
            stage_just_begun=stage_just_begun,
        )

    def opened(self, run: OpenedRun | None) -> None:
        """Take over ``run`` (just opened by ``open_in``): paused until the page says it is
        ready."""
        self.run = run
        self.pause_reasons.add(NOT_STARTED)

    def hello(self) -> dict[str, Any]:
        assert self.run is not None
        engine = self.run.engine
        last = self.run.last_step
        position = engine.task.cells[engine.position]
        window = engine.credit_window_s
        return server_message(
            "hello",
            phase=self.phase,
            map=grid_description(engine.task.grid, engine.task.pit is not None),
            position=list(position),
            last_step=self.manager.step_message(last, self.phase) if last else None,
            goals=engine.goals,
            goals_needed=engine.goals_needed,
            steps_left=engine.steps_left,
            step_ms=self.settings.step_ms,
            episode_end_pause_ms=self.settings.episode_end_pause_ms,
            credit_window_ms=None if window is None else 1000 * window,
            clock_guard_ms=1000 * CLOCK_GUARD_S,
            started=NOT_STARTED not in self.pause_reasons,
            next_seq=max([*self.run.feedback_seqs, *self.unsaved_seqs()], default=0) + 1,
        )

    def unsaved_seqs(self) -> list[int]:
        """Presses given to the learner whose rows are not committed yet."""
        assert self.run is not None
        return [n for kind, n in self.run.unsaved if kind == "feedback"]

    # --- connection -----------------------------------------------------------------------
    async def attach(self, ws: WebSocket) -> None:
        old, self.channel.ws = self.channel.ws, ws
        if old is not None:
            with contextlib.suppress(Exception):
                await old.send_json(
                    server_message("error", code="replaced", message="opened elsewhere")
                )
                await old.close(code=CloseCode.REPLACED)
        await self.event("connect" if old is None else "reconnect")
        await self.channel.send(self.hello())
        if self.schedule.state is ScheduleState.STOPPING:  # the page may never have had it
            await self.channel.send(server_message("stop", phase=self.phase))
        self.resume(DISCONNECTED)

    async def detach(self, ws: WebSocket) -> None:
        if self.channel.ws is not ws:
            return
        self.channel.ws = None
        self.pause(DISCONNECTED)  # first: no step may be taken for a page that is gone
        await self.event("disconnect")

    # --- pause and resume -------------------------------------------------------------------
    def pause(self, reason: str) -> None:
        was_running = not self.pause_reasons
        self.pause_reasons.add(reason)
        self.pauses += 1
        if was_running:
            self.manager.spawn(self.event("pause", reason=reason))
        if reason in (DISCONNECTED, HIDDEN) and self.abandon_task is None:
            self.abandon_task = self.manager.spawn(self._abandon_later())

    def resume(self, reason: str) -> None:
        if reason not in self.pause_reasons:
            return
        self.pause_reasons.discard(reason)
        if not self.pause_reasons:
            self.manager.spawn(self.event("resume", reason=reason))
            interval = self.manager.seconds_to_next_step(self.run.last_step if self.run else None)
            self._plan(self.schedule.resumed(time.monotonic(), self.pauses, interval))
        if not self.pause_reasons & {DISCONNECTED, HIDDEN} and self.abandon_task is not None:
            self.abandon_task.cancel()
            self.abandon_task = None

    async def _abandon_later(self) -> None:
        await asyncio.sleep(self.settings.abandon_after_s)
        self.abandon_task = None
        if self.pause_reasons & {DISCONNECTED, HIDDEN} and not self.closed:
            await self.abandon()

    async def abandon(self) -> None:
        async with self.lock:
            if self.closed:
                return
            if not await self.manager.hold(self.participant_id):
                self.manager.drop(self)  # the participant came back through another process
                return
            self.stop_stepping()
            await self.planned()  # a step being planned is recorded before the run ends
            self.closed = True
            run = self.run

            def op(session: Session) -> None:
                participant = session.get(Participant, self.participant_id)
                assert participant is not None
                if run is not None:
                    end = run.engine.reported_clock
                    self._close(run, "abandoned", end, advance_stage=False)(session)
                participant.stage = "abandoned"
                release_assignment(session, participant)
                record_event(session, participant, "abandoned")

            await self.recorder.write(op)
        self.manager.forget(self)
        if self.channel.ws is not None:
            await self.channel.send(
                server_message("error", code="abandoned", message="this session has ended")
            )
            with contextlib.suppress(Exception):
                await self.channel.ws.close(code=CloseCode.ABANDONED)

    async def moved(self) -> None:
        """Another process took this session over: stop, and make the page reconnect."""
        self.manager.drop(self)
        ws, self.channel.ws = self.channel.ws, None
        if ws is not None:
            with contextlib.suppress(Exception):
                await ws.close(code=CloseCode.ELSEWHERE)

    def _close(
        self, run: OpenedRun, reason: str, end_time: float | None, *, advance_stage: bool
    ) -> Callable[[Session], str]:
        """End the run's engine now; the returned op records it (and moves the stage on)."""
        engine = run.engine
        finished = None if engine.ended else engine.end(end_time, reason)
        return partial(
            close_run,
            participant_id=self.participant_id,
            run_id=run.run_id,
            reason=reason,
            steps=engine.steps,
            goals=engine.goals,
            finished=finished.finished if finished else (),
            snapshot=engine.snapshot(),
            end_time=end_time,
            advance_stage=advance_stage,
        )

    # --- messages ---------------------------------------------------------------------------
    async def handle(self, message: object) -> None:
        handlers: dict[type, Callable[[Any], Awaitable[None]]] = {
            Ready: self.on_ready,
            ShownMsg: self.on_shown,
            FeedbackMsg: self.on_feedback,
            ClockMsg: self.on_clock,
            StoppedMsg: self.on_stopped,
            MoveMsg: self.on_move,
            PingMsg: self.on_ping,
            VisibilityMsg: self.on_visibility,
        }
        await handlers[type(message)](message)

    async def reject(self, code: str, message: str, raw: str | None = None) -> None:
        await self.event("protocol-error", code=code, message=message, raw=(raw or "")[:300])
        await self.channel.send(server_message("error", code=code, message=message))

    async def on_ready(self, _: Ready) -> None:
        if self.run is None:
            raise ProtocolError("out-of-phase", "no live stage")
        self.resume(NOT_STARTED)
        if self.phase != "control" and self.schedule.state is ScheduleState.IDLE:
            self.start_stepping()

    async def on_ping(self, message: PingMsg) -> None:
        if message.rtt_ms is not None:
            self.rtt_ms = message.rtt_ms
        await self.channel.send(
            server_message("pong", id=message.id, t=message.t, server_time=time.time())
        )

    async def on_visibility(self, message: VisibilityMsg) -> None:
        await self.event("hidden" if message.hidden else "visible", message.t)
        if message.hidden:
            self.pause(HIDDEN)
        else:
            self.resume(HIDDEN)

    async def on_move(self, message: MoveMsg) -> None:
        run = self.run
        if run is None or run.engine.learns or run.engine.end_reason is not None:
            raise ProtocolError(
                "out-of-phase", "arrow keys drive the robot only in the control period"
            )
        if self.pause_reasons:
            raise ProtocolError("paused", "press Start first")
        step = run.engine.move(ACTIONS.index(message.action))
        await self.recorder.write_rows(*step_rows(run.run_id, step, self._ordinal()))
        run.last_step = step
        await self.channel.send(self.manager.step_message(step, "control"))
        if step.end_reason is not None:
            await self._finish_phase(step.end_reason, None)

    async def on_shown(self, message: ShownMsg) -> None:
        run = self.run_for(message.phase)
        if run is None:
            raise ProtocolError("out-of-phase", "nothing is being shown")
        if message.step >= run.engine.steps:
            raise ProtocolError("unknown-step", f"step {message.step} has not been sent")
        if message.step not in run.shown_steps:

            def take() -> tuple[Rows, ...]:
                ordinal = self._ordinal(run)
                if run.engine.learns and not run.engine.ended:
                    run.engine.shown(message.step, message.t)  # the page's clock too
                return shown_rows(run.run_id, message.step, message.t, ordinal)

            await self._commit_once(run, ("shown", message.step), take)
            run.shown_steps.add(message.step)
        self.channel.acknowledge_shown(run.phase, message.step)

    async def on_feedback(self, message: FeedbackMsg) -> None:
        run = self.run_for(message.phase)
        if run is None or not run.engine.learns:
            raise ProtocolError(
                "out-of-phase", "reward and punishment count only while the robot learns"
            )
        if message.step >= run.engine.steps:
            raise ProtocolError("unknown-step", f"step {message.step} has not been sent")
        if message.seq not in run.feedback_seqs:
            late = False

            def take() -> tuple[Rows, ...]:
                nonlocal late
                live = not run.engine.ended
                credited = not message.repeat and live
                ordinal = self._ordinal(run) if credited else None
                if credited:
                    late = run.engine.too_late(message.t)  # see docs/protocol.md
                    run.engine.feedback(message.seq, float(message.value), message.t, message.step)
                elif live:  # an auto-repeat, not credited, vouches for the clock all the same
                    run.engine.report_clock(message.t)
                return feedback_rows(
                    run.run_id,
                    seq=message.seq,
                    value=float(message.value),
                    key=message.key,
                    participant_time=message.t,
                    step_on_screen=message.step,
                    auto_repeat=message.repeat,
                    ordinal=ordinal,
                )

            rows = await self._commit_once(run, ("feedback", message.seq), take)
            run.feedback_seqs.add(message.seq)
            if late:
                await self.event("late-press", message.t, seq=message.seq)
            credited = rows[0].rows[0]["ordinal"] is not None  # given to the learner
            self.channel.publish(
                server_message(
                    "feedback", value=message.value, step=message.step, credited=credited
                )
            )
        await self.channel.send(server_message("ack", seq=message.seq))

    async def _commit_once(
        self, run: OpenedRun, key: tuple[str, int], take: Callable[[], tuple[Rows, ...]]
    ) -> tuple[Rows, ...]:
        """Commit a report's rows, once: the first time it comes, ``take`` gives it to the
        engine and builds its rows; sent again while they are being written, it waits for
        that write; sent again after a write that failed, its rows are written again. Returns
        once they are committed; raises if this write failed (the report is then not
        acknowledged, and the page sends it again)."""
        writing = run.writing.get(key)
        rows = run.unsaved.get(key)
        if writing is not None and rows is not None:
            await asyncio.shield(writing)
            return rows
        if rows is None:
            rows = run.unsaved[key] = take()
        writing = run.writing[key] = self.recorder.submit_rows(*rows)
        try:
            await asyncio.shield(writing)
        finally:
            del run.writing[key]
        del run.unsaved[key]
        return rows

    async def on_clock(self, message: ClockMsg) -> None:
        run = self.run_for(message.phase)
        engine = run.engine if run is not None and run is self.run else None
        if engine is not None and not engine.ended:
            engine.report_clock(message.t)
        # a report about an ended run (or the control period) tells nothing that is needed

    async def on_stopped(self, message: StoppedMsg) -> None:
        run = self.run_for(message.phase)
        if run is not None and run is not self.run:
            return  # a repeated confirmation for a run that has ended
        engine = run.engine if run is not None else None
        last_sent = self.pending_step is None and self.planning is None
        if engine is None or not engine.learns or engine.end_reason is None or not last_sent:
            raise ProtocolError("out-of-phase", "the run has not been asked to stop")
        if engine.ended or not self.schedule.stopped(run_over=True):
            return  # a repeated answer (resent after a reconnection)
        # every press the page sent before it stopped has arrived (they precede this message)
        reported = engine.reported_clock
        end = message.t if reported is None else max(message.t, reported)
        self.finish_task = self.manager.spawn(self._finish_stepping(end, confirmed=True))

    # --- the step schedule ------------------------------------------------------------------
    # ``app.schedule`` decides when; here each moment it plans is an entry in the manager's
    # ticker (sends urgent, the rest not), and each entry does what its moment says.
    def start_stepping(self) -> None:
        self._plan(self.schedule.start(time.monotonic(), self.pauses))

    def stop_stepping(self) -> None:
        """No more steps, nor the end of the phase, from this schedule."""
        self.schedule.stop()
        self.pending_step = None
        if self.finish_task is not None:
            self.finish_task.cancel()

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
        run = self.run
        assert run is not None
        engine = run.engine
        verdict = self.schedule.choose(
            time.monotonic(),
            generation,
            paused=bool(self.pause_reasons),
            pauses=self.pauses,
            # the page is not taking its messages, or the last step is still being planned
            busy=self.channel.backlog is not None or self.planning is not None,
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
        try:
            ordinal = self._ordinal()
            # the latest time the page vouched for: steps finish on it, never on a guess
            step = engine.step_due(engine.reported_clock, plan=not off_loop)
        except Exception as error:
            self._step_failed(error)
            return
        if not off_loop:
            self._commit_step(generation, run, step, ordinal, None)
            return
        planning = asyncio.get_running_loop().run_in_executor(
            self.manager.planners, engine.run_pending_plan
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
            if planning.cancelled() or self.closed:  # shutting down, or dropped
                return
            error = planning.exception()
            if error is not None:
                self._step_failed(error)
                return
            step = replace(step, td_updates=planning.result())
        rows = step_rows(run.run_id, step, ordinal)
        try:
            committed = self.recorder.submit_rows(*rows)
        except Exception as error:
            self._step_failed(error)
            return
        run.last_step = step
        if not self.schedule.current(generation):
            return
        self.pending_step = PendingStep(step, rows, committed)
        self._plan(Moment(Do.SEND, self.schedule.next_due, generation))

    async def planned(self) -> None:
        """Wait for a step's planning in flight, before anything reads the learner's values."""
        while self.planning is not None:
            with contextlib.suppress(Exception):
                await asyncio.shield(self.planning)
            await asyncio.sleep(0)  # its done callback runs first and clears it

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
        run = self.run
        assert run is not None
        manager = self.manager
        now = time.monotonic()
        manager.step_lateness_ms.append((now - self.schedule.next_due) * 1000)
        self.channel.send_nowait(manager.step_message(step, run.phase))
        last = run.engine.end_reason is not None  # the last step gets its interval too
        self._plan(self.schedule.sent(now, self.pauses, manager.seconds_to_next_step(step), last))

    # The end of a run is on the participant's clock too: once the last step has had its
    # interval the page is asked to stop, and the run ends for credit at the time it says it
    # stopped (presses sent before it have all arrived), or, if it does not answer within
    # ``stop_wait_s``, at the latest time it reported.
    def _end_stepping(self, generation: int) -> None:
        if self.schedule.end(time.monotonic(), generation):
            assert self.run is not None
            self._ask_to_stop(self.run)

    def _ask_to_stop(self, run: OpenedRun) -> None:
        self.channel.send_nowait(server_message("stop", phase=run.phase))
        self._plan(self.schedule.next_moment)  # the deadline for the page's answer

    def _stop_unconfirmed(self, generation: int) -> None:
        if self.schedule.give_up_waiting(generation):
            assert self.run is not None
            end = self.run.engine.reported_clock
            self.finish_task = self.manager.spawn(self._finish_stepping(end, confirmed=False))

    async def _finish_stepping(self, end_time: float | None, *, confirmed: bool) -> None:
        run = self.run
        assert run is not None
        reason = run.engine.end_reason
        assert reason is not None
        try:
            if not confirmed:
                await self.event("stop-unconfirmed", end_time)
            await self._finish_phase(reason, end_time)
        except asyncio.CancelledError:
            raise
        except Exception as error:
            self._step_failed(error)

    # A step the database could not take is kept and written again, with back-off, until it
    # is: the participant is told that saving is slow, and the run goes on from that step
    # (the engine has taken it; what is stored must say so before the page sees it).
    def _retry_step(self, generation: int, pending: PendingStep) -> None:
        log.warning(
            "writing step %s of participant %s failed (attempt %s); retrying",
            pending.step.step,
            self.participant_id,
            pending.attempts,
            exc_info=pending.committed.exception(),
        )
        if pending.attempts == 1:
            self.channel.send_nowait(
                server_message("error", code="saving", message="saving is slow; please wait")
            )
        delay = min(STEP_RETRY_FIRST_S * 2 ** (pending.attempts - 1), STEP_RETRY_MAX_S)
        self.manager.ticker.call_at(time.monotonic() + delay, self._write_step_again, generation)

    def _write_step_again(self, generation: int) -> None:
        pending = self.pending_step
        if not self.schedule.current(generation) or pending is None:
            return
        pending.attempts += 1
        pending.committed = self.recorder.submit_rows(*pending.rows)
        pending.committed.add_done_callback(lambda _: self._send_step(generation))

    def _step_failed(self, error: BaseException) -> None:
        """A step could not be taken or stored: say so; this schedule takes no more steps."""
        self.schedule.halt()
        log.error("step loop of participant %s failed", self.participant_id, exc_info=error)
        self.channel.send_nowait(
            server_message("error", code="server", message="a server error occurred")
        )

    async def _finish_phase(self, reason: str, end_time: float | None) -> None:
        async with self.lock:
            await self.planned()
            run = self.run
            assert run is not None
            engine = run.engine
            close = self._close(run, reason, end_time, advance_stage=True)

            def close_and_open(session: Session) -> tuple[str, OpenedRun | None]:
                stage = close(session)
                if stage not in LIVE_STAGES:
                    return stage, None
                return self.open_in(session, stage_just_begun=True)

            stage, opened = await self.recorder.write(close_and_open)
            self.schedule.ended()
            self.finish_task = None
            self.ended_runs[run.phase] = run
            ended = server_message(
                "run_end",
                phase=run.phase,
                reason=reason,
                goals=engine.goals,
                steps=engine.steps,
                next=stage,
            )
            if stage in LIVE_STAGES:
                self.opened(opened)
                await self.channel.send(ended)
                await self.channel.send(self.hello())
            else:
                self.closed = True
                self.manager.forget(self)
                await self.manager.let_go(self.participant_id)
                await self.channel.send({**ended, "url": f"/p/{self.token}"})
