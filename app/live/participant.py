"""The live driver: the wall clock and the participant's websocket drive the run's engine.

One ``LiveParticipant`` per participant in a live stage (control, practice, training),
kept by the ``SessionManager`` across reconnects. Practice and training step on a drift-free
schedule (each step due one period after the last, longer after the water: ``agent.timing``),
paused while the socket is gone or the page hidden, and resumed at the same step with the same
agent. A step is committed before it is sent, a press before it is acknowledged. Every
session's timed moments are entries in the manager's one ``Ticker`` (``app.live.ticker``),
run as callbacks, not coroutines sleeping per session. aVI-TAMER's planning runs on the manager's
planning threads (``Learner.act(plan=False)``), and a step is recorded once it is planned.

The parts: the page's channel (``app.live.sending``), the step schedule
(``app.live.schedule``, when to choose, send and end) and its driver (``app.live.stepping``:
take, store and send each step), the sessions of the process (``app.live.manager``); here,
the messages' handlers, pause and abandonment, and the run's lifecycle (open, close,
abandon, move).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from collections.abc import Awaitable, Callable
from typing import TYPE_CHECKING, Any

from fastapi import WebSocket
from sqlalchemy.orm import Session

from agent.gridworld import ACTIONS
from agent.timing import StudyClock
from app.flow import LIVE_STAGES, event_rows, record_event, release_assignment
from app.live.protocol import (
    CLOCK_GUARD_S,
    ClockMsg,
    CloseCode,
    DisplayMsg,
    FocusMsg,
    MoveMsg,
    OtherKeyMsg,
    PingMsg,
    PressMsg,
    ProtocolError,
    Ready,
    ShownMsg,
    StoppedMsg,
    VisibilityMsg,
    hello_message,
    server_message,
)
from app.live.recorder import Recorder, Rows
from app.live.runs import (
    OpenedRun,
    RunSettings,
    open_run,
    press_rows,
    shown_rows,
    step_rows,
)
from app.live.schedule import ScheduleState
from app.live.sending import PageChannel
from app.live.stepping import Stepper
from app.live.token_bucket import TokenBucket
from app.settings import Settings
from kermitbot.study.models import Participant

if TYPE_CHECKING:
    from app.live.manager import SessionManager

log = logging.getLogger(__name__)

NOT_STARTED, DISCONNECTED, HIDDEN, UNFOCUSED = "not-started", "disconnected", "hidden", "unfocused"
AWAY = frozenset({DISCONNECTED, HIDDEN, UNFOCUSED})
"""Pause reasons that mean the participant is away from the task: a run paused for one of
them longer than the abandonment limit is abandoned."""


class LiveParticipant:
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
        self.inbound = TokenBucket(manager.settings.max_messages_per_s)
        """The participant's message budget, kept across reconnections (a new connection
        gets no fresh burst)."""
        self.stepper = Stepper(self)
        """Practice and training's steps, on their schedule."""

    @property
    def settings(self) -> Settings:
        return self.manager.settings

    @property
    def recorder(self) -> Recorder:
        return self.manager.recorder

    @property
    def paused(self) -> bool:
        return bool(self.pause_reasons)

    @property
    def phase(self) -> str:
        return self.run.phase if self.run else "none"

    def run_for(self, phase: str | None) -> OpenedRun | None:
        """The run a message is about: the current one, or an earlier phase's."""
        if phase is None or (self.run is not None and phase == self.run.phase):
            return self.run
        return self.ended_runs.get(phase)

    async def event(
        self, kind: str, t: float | None = None, *, run: OpenedRun | None = None, **detail: Any
    ) -> None:
        """Record a connection event, of ``run`` (the current run's by default). Events go in
        the hot-path lane, in the order they happen; their order against the stage and run
        events of phase changes (the ops lane) is their ``server_time``, stamped here."""
        run = run or self.run
        run_id = run.run_id if run else None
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
        settings = RunSettings(
            self.settings.control_goals,
            self.settings.practice_steps,
            StudyClock(self.manager.step_s, self.manager.pause_s),
        )
        return participant.stage, open_run(
            session, participant, settings, stage_just_begun=stage_just_begun
        )

    def opened(self, run: OpenedRun | None) -> None:
        """Take over ``run`` (just opened by ``open_in``): paused until the page says it is
        ready. A run rebuilt part-way (another process drove it, or this one before it was
        restarted) was started by its participant already: their page goes on with it at
        once, as after a reconnection to the same process, without asking again."""
        self.run = run
        if run is None or run.last_step is None:
            self.pause_reasons.add(NOT_STARTED)
        else:
            self.pause_reasons.discard(NOT_STARTED)
        self._engine_follows_pause()

    def hello(self) -> dict[str, Any]:
        run = self.run
        assert run is not None
        last = run.last_step
        return hello_message(
            run.phase,
            run.engine,
            self.manager.step_message(last, run.phase) if last else None,
            step_ms=self.settings.step_ms,
            episode_end_pause_ms=self.settings.episode_end_pause_ms,
            started=NOT_STARTED not in self.pause_reasons,
            next_seq=run.next_seq,
        )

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
        if self.stepper.state is ScheduleState.STOPPING:  # the page may never have had it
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
        self._engine_follows_pause()
        if was_running:
            self.manager.spawn(self.event("pause", reason=reason))
        if reason in AWAY and self.abandon_task is None:
            self.abandon_task = self.manager.spawn(self._abandon_later())

    def resume(self, reason: str) -> None:
        if reason not in self.pause_reasons:
            return
        self.pause_reasons.discard(reason)
        self._engine_follows_pause()
        if not self.pause_reasons:
            self.manager.spawn(self.event("resume", reason=reason))
            self.stepper.resumed()
        if not self.pause_reasons & AWAY and self.abandon_task is not None:
            self.abandon_task.cancel()
            self.abandon_task = None

    def _engine_follows_pause(self) -> None:
        """The run's engine is paused while the session is, for whatever reasons (it takes no
        step meanwhile), as the simulation and the replay pause it."""
        engine = self.run.engine if self.run is not None else None
        if engine is not None and not engine.ended:
            if self.pause_reasons:
                engine.pause()
            else:
                engine.resume()

    async def _abandon_later(self) -> None:
        await asyncio.sleep(self.settings.abandon_after_s)
        self.abandon_task = None
        if self.pause_reasons & AWAY and not self.closed:
            await self.abandon()

    async def abandon(self) -> None:
        async with self.lock:
            if self.closed:
                return
            if not await self.manager.hold(self.participant_id):
                self.manager.drop(self)  # the participant came back through another process
                return
            self.stepper.stop()
            await self.stepper.planned()  # a step being planned is recorded before the run ends
            self.closed = True
            run = self.run

            def op(session: Session) -> None:
                participant = session.get(Participant, self.participant_id)
                assert participant is not None
                if run is not None:
                    end = run.engine.reported_clock
                    run.closing(self.participant_id, "abandoned", end, advance_stage=False)(session)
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

    # --- messages ---------------------------------------------------------------------------
    async def handle(self, message: object) -> None:
        handlers: dict[type, Callable[[Any], Awaitable[None]]] = {
            Ready: self.on_ready,
            ShownMsg: self.on_shown,
            PressMsg: self.on_press,
            ClockMsg: self.on_clock,
            StoppedMsg: self.on_stopped,
            MoveMsg: self.on_move,
            PingMsg: self.on_ping,
            VisibilityMsg: self.on_visibility,
            FocusMsg: self.on_focus,
            OtherKeyMsg: self.on_other_key,
            DisplayMsg: self.on_display,
        }
        await handlers[type(message)](message)

    async def reject(self, code: str, message: str, raw: str | None = None) -> None:
        self.manager.metrics.refused(code)
        await self.event("protocol-error", code=code, message=message, raw=(raw or "")[:300])
        await self.channel.send(server_message("error", code=code, message=message))

    async def on_ready(self, _: Ready) -> None:
        run = self.run
        if run is None:
            raise ProtocolError("out-of-phase", "no live stage")
        self.resume(NOT_STARTED)
        reason = run.engine.end_reason
        if not run.engine.learns and reason is not None:
            # The control period's last move reached its goals, but the process driving it
            # stopped before the next phase began (its move committed, the phase change
            # not): begin the next phase now, as that move would have.
            await self.finish_phase(reason, None)
            return
        if self.phase != "control" and self.stepper.state is ScheduleState.IDLE:
            self.stepper.start()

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

    async def on_focus(self, message: FocusMsg) -> None:
        await self.event("focus-back" if message.focused else "focus-lost", message.t)
        if message.focused:
            self.resume(UNFOCUSED)
        else:
            self.pause(UNFOCUSED)

    async def on_other_key(self, message: OtherKeyMsg) -> None:
        await self.event("other-key", message.t, key=message.key, code=message.code)

    async def on_display(self, message: DisplayMsg) -> None:
        run = self.run_for(message.phase)
        if run is None:
            raise ProtocolError("out-of-phase", "no run to measure the display in")
        await self.event("display", run=run, **message.model_dump(exclude={"type", "phase"}))

    async def on_move(self, message: MoveMsg) -> None:
        run = self.run
        if run is None or run.engine.learns or run.engine.end_reason is not None:
            raise ProtocolError(
                "out-of-phase", "arrow keys drive the robot only in the control period"
            )
        if self.pause_reasons:
            raise ProtocolError("paused", "press Start first")
        step = run.engine.move(ACTIONS.index(message.action))
        await self.recorder.write_rows(*step_rows(run.run_id, step, run.take_ordinal()))
        run.last_step = step
        await self.channel.send(self.manager.step_message(step, "control"))
        if step.end_reason is not None:
            await self.finish_phase(step.end_reason, None)

    async def on_shown(self, message: ShownMsg) -> None:
        run = self.run_for(message.phase)
        if run is None:
            raise ProtocolError("out-of-phase", "nothing is being shown")
        if message.step >= run.engine.steps:
            raise ProtocolError("unknown-step", f"step {message.step} has not been sent")
        clock = message.clock
        if message.step not in run.shown_steps:
            # how long the page held the report, so that the stored server time is when a
            # report sent at the frame would have arrived (docs/protocol.md, shown)
            held_s = 0.0 if clock is None else max(0.0, clock + CLOCK_GUARD_S - message.t)

            def take() -> tuple[Rows, ...]:
                ordinal = run.take_ordinal()
                if run.engine.learns and not run.engine.ended:
                    run.engine.shown(message.step, message.t)  # the page's clock too
                    if clock is not None:
                        run.engine.report_clock(clock)
                return shown_rows(run.run_id, message.step, message.t, ordinal, held_s)

            await run.commit_once(self.recorder, ("shown", message.step), take)
            run.shown_steps.add(message.step)
        elif clock is not None and run.engine.learns and not run.engine.ended:
            run.engine.report_clock(clock)  # a report sent again: its clock still holds
        self.channel.acknowledge_shown(run.phase, message.step)

    async def on_press(self, message: PressMsg) -> None:
        run = self.run_for(message.phase)
        if run is None or not run.engine.learns:
            raise ProtocolError(
                "out-of-phase", "reward and punishment count only while the robot learns"
            )
        if message.step >= run.engine.steps:
            raise ProtocolError("unknown-step", f"step {message.step} has not been sent")
        if message.seq not in run.press_seqs:
            late = False

            def take() -> tuple[Rows, ...]:
                nonlocal late
                live = not run.engine.ended
                credited = not message.repeat and live
                ordinal = run.take_ordinal() if credited else None
                if credited:
                    late = run.engine.too_late(message.t)  # see docs/protocol.md
                    run.engine.press(message.seq, float(message.value), message.t, message.step)
                elif live:  # an auto-repeat, not credited, vouches for the clock all the same
                    run.engine.report_clock(message.t)
                return press_rows(
                    run.run_id,
                    seq=message.seq,
                    value=float(message.value),
                    key=message.key,
                    code=message.code,
                    participant_time=message.t,
                    step_on_screen=message.step,
                    auto_repeat=message.repeat,
                    ordinal=ordinal,
                )

            rows = await run.commit_once(self.recorder, ("press", message.seq), take)
            run.press_seqs.add(message.seq)
            if late:
                await self.event("late-press", message.t, seq=message.seq)
            credited = rows[0].rows[0]["ordinal"] is not None  # given to the learner
            self.channel.publish(
                server_message("press", value=message.value, step=message.step, credited=credited)
            )
        await self.channel.send(server_message("ack", seq=message.seq))

    async def on_clock(self, message: ClockMsg) -> None:
        run = self.run_for(message.phase)
        engine = run.engine if run is not None and run is self.run else None
        if engine is not None and not engine.ended:
            engine.report_clock(message.t)
        # a report about an ended run (or the control period) tells nothing that is needed

    async def on_stopped(self, message: StoppedMsg) -> None:
        self.stepper.stopped(self.run_for(message.phase), message)

    async def finish_phase(self, reason: str, end_time: float | None) -> None:
        async with self.lock:
            await self.stepper.planned()
            run = self.run
            assert run is not None
            engine = run.engine
            close = run.closing(self.participant_id, reason, end_time, advance_stage=True)

            def close_and_open(session: Session) -> tuple[str, OpenedRun | None]:
                stage = close(session)
                if stage not in LIVE_STAGES:
                    return stage, None
                return self.open_in(session, stage_just_begun=True)

            stage, opened = await self.recorder.write(close_and_open)
            self.stepper.ended()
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
