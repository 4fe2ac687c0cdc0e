"""The live driver: the wall clock and the participant's websocket drive the session engine.

One ``ParticipantSession`` per participant in a live stage (control, practice, training),
kept by the ``SessionManager`` across reconnects. Practice and training step on a drift-free
schedule (each step due one period after the last, longer after the water: ``agent.timing``),
paused while the socket is gone or the page hidden, and resumed at the same step with the same
agent. A step is committed before it is sent, a press before it is acknowledged. Every
session's timed moments are entries in the manager's one ``Ticker`` (``app.ticker``), run as
callbacks, not coroutines sleeping per session. aVI-TAMER's planning runs on the manager's
planning threads (``Learner.act(plan=False)``), and a step is recorded once it is planned.

"shown" reports are acknowledged in the ``acks`` field of the next message the participant is
sent (normally the next step), or by an ``ack`` of their own when none goes out within
``SHOWN_ACK_WAIT`` steps: one message less per step.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import os
import threading
import time
from collections import deque
from collections.abc import Awaitable, Callable, Iterable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace
from functools import partial
from typing import Any

import orjson
from fastapi import WebSocket
from sqlalchemy.orm import Session

from agent.engine import ControlEngine, SessionEngine, StepTaken
from agent.gridworld import ACTIONS, GridMap
from agent.timing import seconds_to_next_step, seconds_to_start_drawn
from app import leases
from app.collector import Pauses
from app.db.models import Participant
from app.flow import LIVE_STAGES, event_rows, record_event, release_assignment
from app.protocol import (
    CLOCK_GUARD_S,
    ClockMsg,
    FeedbackMsg,
    MoveMsg,
    PingMsg,
    ProtocolError,
    Ready,
    ShownMsg,
    StoppedMsg,
    VisibilityMsg,
    server_message,
)
from app.recorder import Recorder
from app.runs import OpenedRun, close_run, feedback_rows, open_run, shown_rows, step_rows
from app.settings import Settings
from app.ticker import Ticker, start_eagerly

log = logging.getLogger(__name__)

NOT_STARTED, DISCONNECTED, HIDDEN = "not-started", "disconnected", "hidden"
WATCHED = ("hello", "step", "run_end")  # what an admin's live view is sent (and "feedback")
SHOWN_ACK_WAIT = 1.5
"""Step periods a "shown" acknowledgement waits for a message to ride on (the next step is
due within one)."""


def grid_description(grid: GridMap, pit: bool) -> dict[str, Any]:
    return {
        "name": grid.name,
        "width": grid.width,
        "height": grid.height,
        "open": sorted([list(c) for c in grid.open_cells]),
        "walls": sorted(sorted([list(a), list(b)]) for a, b in (tuple(w) for w in grid.walls)),
        "start": list(grid.start),
        "goal": list(grid.goal),
        "pit": list(grid.pit) if pit and grid.pit else None,
    }


def step_message(step: StepTaken, phase: str, step_s: float, pause_s: float) -> dict[str, Any]:
    """A move as the page draws it. After a move into the water or the pit the page draws the
    robot at the start ``start_drawn_after_ms`` later, as the study's loop did
    (``agent.timing``)."""
    reached_end = step.goal or step.pit
    return server_message(
        "step",
        phase=phase,
        step=step.step,
        prev=list(step.cell),
        cell=list(step.next_cell),
        action=ACTIONS[step.action],
        episode=step.episode,
        goal=step.goal,
        pit=step.pit,
        goals=step.goals,
        steps_left=step.steps_left,
        start_drawn_after_ms=(
            round(1000 * seconds_to_start_drawn(step_s, pause_s)) if reached_end else None
        ),
        server_time=time.time(),
    )


def summary(values_ms: Iterable[float]) -> str:
    values = sorted(values_ms)
    if not values:
        return "0"
    p99 = values[min(len(values) - 1, int(len(values) * 0.99))]
    return (
        f"{len(values)}: p50 {values[len(values) // 2]:.1f} ms, p99 {p99:.1f} ms, "
        f"max {values[-1]:.1f} ms"
    )


class ParticipantSession:
    def __init__(self, manager: SessionManager, participant_id: int, token: str) -> None:
        self.manager = manager
        self.participant_id = participant_id
        self.token = token
        self.ws: WebSocket | None = None
        self.run: OpenedRun | None = None
        self.ended_runs: dict[str, OpenedRun] = {}  # late reports still land in their own run
        self.pause_reasons: set[str] = {NOT_STARTED, DISCONNECTED}
        self.pauses = 0  # how many times the session was paused, ever
        self.abandon_task: asyncio.Task[None] | None = None
        self.evidence: float | None = None
        """The latest participant time the page has reported in this run ("shown", a press,
        a clock report): the page has sent every press stamped before it, and messages
        arrive in order, so all of those have arrived. Steps finish on it, never on a guess."""
        self.awaiting_stop = False
        """The run's last step has had its interval: ``stop`` was sent, ``stopped`` awaited."""
        self.lock = asyncio.Lock()
        self.closed = False
        self.rtt_ms: float | None = None
        self.watchers: set[asyncio.Queue[dict[str, Any]]] = set()
        self.shown_acks: list[dict[str, Any]] = []
        """Committed "shown" reports not yet acknowledged to the page."""
        self.acks_due = 0.0  # when the oldest of them must be acknowledged, at the latest
        self.ack_planned = False  # the ticker holds a deadline check for them
        self.backlog: tuple[WebSocket, deque[str], asyncio.Future[None]] | None = None
        """Messages waiting behind a send the socket could not take at once, in order."""
        # the step schedule (see "the step schedule" below)
        self.stepping = False  # from the page's "ready" until the stepping phase has ended
        self.step_generation = 0  # bumped to disown every moment already in the ticker
        self.next_due = 0.0  # when the next step is to be sent (monotonic seconds)
        self.pauses_seen = 0  # ``pauses`` when the last step was sent
        self.waiting_for_resume = False
        self.pending_step: tuple[StepTaken, asyncio.Future[None]] | None = None
        self.planning: asyncio.Future[int] | None = None
        """A step's planning running on a planning thread (``_choose_step``)."""
        self.finish_task: asyncio.Task[None] | None = None

    def publish(self, message: dict[str, Any]) -> None:
        """Copy a message to every admin watching this session (read-only live view)."""
        for queue in self.watchers:
            if queue.qsize() < 1000:  # a stalled watcher never slows the participant
                queue.put_nowait(message)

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
            stage_just_begun=stage_just_begun,
        )

    def opened(self, run: OpenedRun | None) -> None:
        """Take over ``run`` (just opened by ``open_in``): paused until the page says it is
        ready."""
        self.run = run
        self.evidence = None
        if run is not None and isinstance(run.engine, SessionEngine):
            clock = run.engine.learner.credit.clock  # a resumed run: what its log reported
            self.evidence = clock if math.isfinite(clock) else None
        self.awaiting_stop = False
        self.pause_reasons.add(NOT_STARTED)

    def reported(self, t: float) -> None:
        """The page reported participant time ``t`` in the current run."""
        if self.evidence is None or t > self.evidence:
            self.evidence = t

    def hello(self) -> dict[str, Any]:
        assert self.run is not None
        engine = self.run.engine
        last = self.run.last_step
        position = engine.task.cells[engine.position]
        window_ms = None
        if isinstance(engine, SessionEngine):
            goals, steps_left = engine.goals, engine.steps_left
            window_ms = 1000 * engine.learner.credit.delay.max_delay
        else:
            goals, steps_left = engine.goals, None
        return server_message(
            "hello",
            phase=self.phase,
            map=grid_description(engine.task.grid, engine.task.pit is not None),
            position=list(position),
            last_step=self.manager.step_message(last, self.phase) if last else None,
            goals=goals,
            goals_needed=engine.goals_needed if isinstance(engine, ControlEngine) else None,
            steps_left=steps_left,
            step_ms=self.settings.step_ms,
            episode_end_pause_ms=self.settings.episode_end_pause_ms,
            credit_window_ms=window_ms,
            clock_guard_ms=1000 * CLOCK_GUARD_S,
            started=NOT_STARTED not in self.pause_reasons,
            next_seq=max(self.run.feedback_seqs, default=0) + 1,
        )

    # --- connection -----------------------------------------------------------------------
    async def attach(self, ws: WebSocket) -> None:
        old, self.ws = self.ws, ws
        if old is not None:
            with contextlib.suppress(Exception):
                await old.send_json(
                    server_message("error", code="replaced", message="opened elsewhere")
                )
                await old.close(code=4000)
        await self.event("connect" if old is None else "reconnect")
        await self.send(self.hello())
        if self.awaiting_stop:  # the page may never have had it
            await self.send(server_message("stop", phase=self.phase))
        self.resume(DISCONNECTED)

    async def detach(self, ws: WebSocket) -> None:
        if self.ws is not ws:
            return
        self.ws = None
        self.pause(DISCONNECTED)  # first: no step may be taken for a page that is gone
        await self.event("disconnect")

    async def send(self, message: dict[str, Any]) -> None:
        """Send, and wait while the socket is not taking what it was sent (so that a page
        that stops reading holds up its own messages, never unboundedly)."""
        self.send_nowait(message)
        backlog = self.backlog
        if backlog is not None:
            await asyncio.wait((backlog[2],))

    def send_nowait(self, message: dict[str, Any]) -> None:
        """Send now, in order with everything sent before; a timed callback's way to send."""
        if message["type"] in WATCHED:
            self.publish(message)
        ws = self.ws
        if ws is None:
            return  # pending acknowledgements wait: the page resends its outbox on reconnect
        if self.shown_acks:
            message = {**message, "acks": self.shown_acks}
            self.shown_acks = []
        # orjson: cheaper than json.dumps, on the hottest path there is
        text = orjson.dumps(message).decode()
        backlog = self.backlog
        if backlog is not None and backlog[0] is ws:
            backlog[1].append(text)
            return
        try:
            rest = start_eagerly(ws.send_text(text))
        except Exception:  # the socket died under us: the receive loop will see it too
            log.debug("send failed for participant %s", self.participant_id)
            return
        if rest is not None:
            queue: deque[str] = deque()
            self.backlog = (ws, queue, self.manager.spawn(self._drain(ws, queue, rest)))

    async def _drain(self, ws: WebSocket, queue: deque[str], first: asyncio.Task[None]) -> None:
        try:
            await first
            while queue:
                await ws.send_text(queue.popleft())
        except Exception:  # the socket died: what it missed, the page asks for on reconnect
            log.debug("send failed for participant %s", self.participant_id)
        finally:
            if self.backlog is not None and self.backlog[0] is ws:
                self.backlog = None

    def acknowledge_shown(self, phase: str, step: int) -> None:
        """Acknowledge a committed "shown" report with the next message sent, or on its own
        after ``SHOWN_ACK_WAIT`` step periods."""
        if not self.shown_acks:
            self.acks_due = time.monotonic() + SHOWN_ACK_WAIT * self.manager.step_s
        self.shown_acks.append({"shown": step, "phase": phase})
        if not self.ack_planned:
            self.ack_planned = True
            self.manager.ticker.call_at(self.acks_due, self._acknowledge_if_due, urgent=True)

    def _acknowledge_if_due(self, _: object) -> None:
        self.ack_planned = False
        if not self.shown_acks or self.ws is None:
            return  # carried by a message sent since, or kept for the page's reconnection
        if self.acks_due > time.monotonic() + self.manager.ticker.slack_s:
            # acknowledgements made after the deadline checked for were carried
            self.ack_planned = True
            self.manager.ticker.call_at(self.acks_due, self._acknowledge_if_due, urgent=True)
            return
        self.send_nowait(server_message("ack"))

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
            if self.waiting_for_resume:
                self._resume_stepping()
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
                    self._close(run, "abandoned", self.evidence, advance_stage=False)(session)
                participant.stage = "abandoned"
                release_assignment(session, participant)
                record_event(session, participant, "abandoned")

            await self.recorder.write(op)
        self.manager.forget(self)
        if self.ws is not None:
            await self.send(
                server_message("error", code="abandoned", message="this session has ended")
            )
            with contextlib.suppress(Exception):
                await self.ws.close(code=4001)

    async def moved(self) -> None:
        """Another process took this session over: stop, and make the page reconnect."""
        self.manager.drop(self)
        ws, self.ws = self.ws, None
        if ws is not None:
            with contextlib.suppress(Exception):
                await ws.close(code=4003)

    def _close(
        self, run: OpenedRun, reason: str, end_time: float | None, *, advance_stage: bool
    ) -> Callable[[Session], str]:
        """End the run's engine now; the returned op records it (and moves the stage on)."""
        engine = run.engine
        finished = None
        if isinstance(engine, SessionEngine) and not engine.ended:
            finished = engine.end(end_time, reason)
        return partial(
            close_run,
            participant_id=self.participant_id,
            run_id=run.run_id,
            reason=reason,
            steps=engine.steps,
            goals=engine.goals,
            finished=finished.finished if finished else (),
            snapshot=engine.learner.snapshot() if isinstance(engine, SessionEngine) else None,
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
        await self.send(server_message("error", code=code, message=message))

    async def on_ready(self, _: Ready) -> None:
        if self.run is None:
            raise ProtocolError("out-of-phase", "no live stage")
        self.resume(NOT_STARTED)
        if self.phase != "control" and not self.stepping:
            self.start_stepping()

    async def on_ping(self, message: PingMsg) -> None:
        if message.rtt_ms is not None:
            self.rtt_ms = message.rtt_ms
        await self.send(server_message("pong", id=message.id, t=message.t, server_time=time.time()))

    async def on_visibility(self, message: VisibilityMsg) -> None:
        await self.event("hidden" if message.hidden else "visible", message.t)
        if message.hidden:
            self.pause(HIDDEN)
        else:
            self.resume(HIDDEN)

    async def on_move(self, message: MoveMsg) -> None:
        run = self.run
        if run is None or not isinstance(run.engine, ControlEngine) or run.engine.done:
            raise ProtocolError(
                "out-of-phase", "arrow keys drive the robot only in the control period"
            )
        if self.pause_reasons:
            raise ProtocolError("paused", "press Start first")
        step = run.engine.move(ACTIONS.index(message.action))
        await self.recorder.write_rows(*step_rows(run.run_id, step, self._ordinal()))
        run.last_step = step
        await self.send(self.manager.step_message(step, "control"))
        if run.engine.done:
            await self._finish_phase(step.end_reason or "goals", None)

    async def on_shown(self, message: ShownMsg) -> None:
        run = self.run_for(message.phase)
        if run is None:
            raise ProtocolError("out-of-phase", "nothing is being shown")
        if message.step >= run.engine.steps:
            raise ProtocolError("unknown-step", f"step {message.step} has not been sent")
        if message.step not in run.shown_steps:
            run.shown_steps.add(message.step)
            ordinal = self._ordinal(run)
            if isinstance(run.engine, SessionEngine) and not run.engine.ended:
                run.engine.shown(message.step, message.t)
                self.reported(message.t)
            await self.recorder.write_rows(
                *shown_rows(run.run_id, message.step, message.t, ordinal)
            )
        self.acknowledge_shown(run.phase, message.step)

    async def on_feedback(self, message: FeedbackMsg) -> None:
        run = self.run_for(message.phase)
        if run is None or not isinstance(run.engine, SessionEngine):
            raise ProtocolError(
                "out-of-phase", "reward and punishment count only while the robot learns"
            )
        if message.step >= run.engine.steps:
            raise ProtocolError("unknown-step", f"step {message.step} has not been sent")
        if message.seq not in run.feedback_seqs:
            run.feedback_seqs.add(message.seq)
            live = not run.engine.ended
            credited = not message.repeat and live
            ordinal = self._ordinal(run) if credited else None
            if credited:
                if run.engine.learner.credit.too_late(message.t):  # see docs/protocol.md
                    await self.event("late-press", message.t, seq=message.seq)
                run.engine.feedback(message.seq, float(message.value), message.t, message.step)
            if live:
                self.reported(message.t)
            await self.recorder.write_rows(
                *feedback_rows(
                    run.run_id,
                    seq=message.seq,
                    value=float(message.value),
                    key=message.key,
                    participant_time=message.t,
                    step_on_screen=message.step,
                    auto_repeat=message.repeat,
                    ordinal=ordinal,
                )
            )
            self.publish(
                server_message(
                    "feedback", value=message.value, step=message.step, credited=credited
                )
            )
        await self.send(server_message("ack", seq=message.seq))

    async def on_clock(self, message: ClockMsg) -> None:
        run = self.run_for(message.phase)
        engine = run.engine if run is not None and run is self.run else None
        if isinstance(engine, SessionEngine) and not engine.ended:
            self.reported(message.t)
        # a report about an ended run (or the control period) tells nothing that is needed

    async def on_stopped(self, message: StoppedMsg) -> None:
        run = self.run_for(message.phase)
        if run is not None and run is not self.run:
            return  # a repeated confirmation for a run that has ended
        engine = run.engine if run is not None else None
        last_sent = self.pending_step is None and self.planning is None
        if not isinstance(engine, SessionEngine) or engine.end_reason is None or not last_sent:
            raise ProtocolError("out-of-phase", "the run has not been asked to stop")
        if engine.ended or self.finish_task is not None:
            return  # a repeated answer (resent after a reconnection)
        # Accepted also when not awaited: a page answering the ``stop`` of a server process
        # that died before the answer came resends it on reconnecting.
        self.awaiting_stop = False
        # every press the page sent before it stopped has arrived (they precede this message)
        end = message.t if self.evidence is None else max(message.t, self.evidence)
        self.finish_task = self.manager.spawn(self._finish_stepping(end, confirmed=True))

    # --- the step schedule ------------------------------------------------------------------
    # Each step is chosen and committed ``lead_s`` before it is due and sent at its due time,
    # so commit latency never lands in the interval the participant sees. A pause at any
    # moment between a step's send and the next step's choice skips that choice; once the
    # pause is over, the step on screen gets a fresh interval. Each moment is an entry in the
    # manager's ticker carrying the schedule's generation: a stopped schedule's entries find
    # a newer generation and do nothing. Sends are urgent entries, choices are not.
    def start_stepping(self) -> None:
        self.stepping = True
        self.step_generation += 1
        self.next_due = time.monotonic()
        self.pauses_seen = self.pauses
        self._plan_choice()

    def stop_stepping(self) -> None:
        """No more steps, nor the end of the phase, from this schedule."""
        self.step_generation += 1
        self.waiting_for_resume = False
        self.awaiting_stop = False
        self.pending_step = None
        if self.finish_task is not None:
            self.finish_task.cancel()

    def _plan_choice(self) -> None:
        manager = self.manager
        manager.ticker.call_at(
            self.next_due - manager.lead_s, self._choose_step, self.step_generation
        )

    def _resume_stepping(self) -> None:
        self.waiting_for_resume = False
        last = self.run.last_step if self.run is not None else None
        self.next_due = time.monotonic() + self.manager.seconds_to_next_step(last)
        self.pauses_seen = self.pauses
        self._plan_choice()

    def _choose_step(self, generation: int) -> None:
        if generation != self.step_generation:
            return
        if self.pause_reasons or self.pauses != self.pauses_seen:  # paused at any time since
            if self.pause_reasons:
                self.waiting_for_resume = True  # ``resume`` plans the next choice
            else:
                self._resume_stepping()
            return
        if self.backlog is not None or self.planning is not None:
            # the page is not taking its messages, or the last step is still being planned
            # (an earlier schedule's): no step for now
            self.next_due = time.monotonic() + self.manager.step_s
            self._plan_choice()
            return
        run = self.run
        assert run is not None and isinstance(run.engine, SessionEngine)
        engine = run.engine
        if engine.end_reason is not None:  # the last step was taken before a crash or a pause
            self._end_stepping(generation)
            return
        # A heavy planner (aVI-TAMER) plans on the manager's planning threads, off the event
        # loop. The step's ordinal is taken now, so the replay applies every press and report
        # that reaches the learner during the planning after this step, as it happened.
        off_loop = engine.learner.plans_off_loop
        try:
            ordinal = self._ordinal()
            step = engine.step_due(self.evidence, plan=not off_loop)
        except Exception as error:
            self._step_failed(error)
            return
        if not off_loop:
            self._commit_step(generation, run, step, ordinal, None)
            return
        planning = asyncio.get_running_loop().run_in_executor(
            self.manager.planners, engine.learner.run_pending_plan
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
        try:
            committed = self.recorder.submit_rows(*step_rows(run.run_id, step, ordinal))
        except Exception as error:
            self._step_failed(error)
            return
        run.last_step = step
        if generation != self.step_generation:
            return
        self.pending_step = (step, committed)
        self.manager.ticker.call_at(self.next_due, self._send_step, generation, urgent=True)

    async def planned(self) -> None:
        """Wait for a step's planning in flight, before anything reads the learner's values."""
        while self.planning is not None:
            with contextlib.suppress(Exception):
                await asyncio.shield(self.planning)
            await asyncio.sleep(0)  # its done callback runs first and clears it

    def _send_step(self, generation: int) -> None:
        if generation != self.step_generation or self.pending_step is None:
            return
        step, committed = self.pending_step
        if not committed.done():  # the commit is late: send the step the moment it is in
            committed.add_done_callback(lambda _: self._send_step(generation))
            return
        self.pending_step = None
        error = committed.exception() if not committed.cancelled() else asyncio.CancelledError()
        if error is not None:
            self._step_failed(error)
            return
        run = self.run
        assert run is not None and isinstance(run.engine, SessionEngine)
        manager = self.manager
        now = time.monotonic()
        manager.step_lateness_ms.append((now - self.next_due) * 1000)
        self.send_nowait(manager.step_message(step, run.phase))
        self.next_due += manager.seconds_to_next_step(step)
        if now - self.next_due > manager.step_s:  # fell a whole step behind: no burst
            self.next_due = now
        self.pauses_seen = self.pauses
        if run.engine.end_reason is None:
            self._plan_choice()
        else:  # the last step gets its interval too
            manager.ticker.call_at(self.next_due, self._end_stepping, generation)

    # The end of a run is on the participant's clock too: once the last step has had its
    # interval the page is asked to stop, and the run ends for credit at the time it says it
    # stopped (presses sent before it have all arrived), or, if it does not answer within
    # ``stop_wait_s``, at the latest time it reported.
    def _end_stepping(self, generation: int) -> None:
        if generation != self.step_generation or self.awaiting_stop or self.finish_task is not None:
            return
        run = self.run
        assert run is not None
        self.awaiting_stop = True
        self.send_nowait(server_message("stop", phase=run.phase))
        wait_until = time.monotonic() + self.settings.stop_wait_s
        self.manager.ticker.call_at(wait_until, self._stop_unconfirmed, generation)

    def _stop_unconfirmed(self, generation: int) -> None:
        if generation != self.step_generation or not self.awaiting_stop:
            return
        self.awaiting_stop = False
        self.finish_task = self.manager.spawn(self._finish_stepping(self.evidence, confirmed=False))

    async def _finish_stepping(self, end_time: float | None, *, confirmed: bool) -> None:
        run = self.run
        assert run is not None and isinstance(run.engine, SessionEngine)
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

    def _step_failed(self, error: BaseException) -> None:
        """A step could not be taken or stored: say so; this schedule takes no more steps."""
        self.step_generation += 1
        log.error("step loop of participant %s failed", self.participant_id, exc_info=error)
        self.send_nowait(server_message("error", code="server", message="a server error occurred"))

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
            self.stepping = False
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
                await self.send(ended)
                await self.send(self.hello())
            else:
                self.closed = True
                self.manager.forget(self)
                await self.manager.let_go(self.participant_id)
                await self.send({**ended, "url": f"/p/{self.token}"})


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

    def __init__(self, settings: Settings, recorder: Recorder) -> None:
        self.settings = settings
        self.recorder = recorder
        self.owner = leases.new_owner_id()
        self.sessions: dict[int, ParticipantSession] = {}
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

    def start(self) -> None:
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
            connected = {pid for pid, s in self.sessions.items() if s.ws is not None}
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

    def drop(self, session: ParticipantSession) -> None:
        """Forget a session another process now drives (nothing more is written for it)."""
        session.closed = True
        session.stop_stepping()
        if session.abandon_task is not None:
            session.abandon_task.cancel()
        self.forget(session)

    async def session_for(self, participant_id: int, token: str) -> ParticipantSession | None:
        """The participant's live session, opened or rebuilt; None outside live stages.
        Raises ``LeaseHeldError`` while another live process drives it. Taking the lease
        and opening the run are one transaction."""
        kept = self.sessions.get(participant_id)
        fresh = (
            None
            if kept is not None and not kept.closed
            else ParticipantSession(self, participant_id, token)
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

    def forget(self, session: ParticipantSession) -> None:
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
