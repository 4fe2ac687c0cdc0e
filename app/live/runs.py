"""Database side of runs: opening a phase's run, recording steps and presses, rebuilding an
engine from the log (the replay driver), closing a run. All functions take a Session and
are called inside the recorder's group commits or a request's transaction."""

from __future__ import annotations

import asyncio
import secrets
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from functools import partial
from typing import Any

from sqlalchemy import bindparam, insert, select, update
from sqlalchemy.orm import Session

from agent.credit import FinishedStep
from agent.engine import (
    ControlEngine,
    ControlSpec,
    Engine,
    LearnerEngine,
    RunFinished,
    RunSpec,
    StepTaken,
    load_run_spec,
)
from agent.gridworld import TaskSpec
from agent.replay import events_from_log, replay_run
from agent.timing import StudyClock
from app.flow import advance, assign_condition, next_stage, record_event
from app.live.recorder import Recorder, Rows
from kermitbot.study.models import (
    Condition,
    Credit,
    Experiment,
    Participant,
    Press,
    Run,
    Step,
    utcnow,
)
from kermitbot.study.rows import credit_rows, press_row, step_row


@dataclass
class OpenedRun:
    run_id: int
    phase: str
    spec: dict[str, Any]
    seed: int
    engine: Engine
    next_ordinal: int
    shown_steps: set[int]
    """Steps whose "shown" report is committed."""
    press_seqs: set[int]
    """Presses committed."""
    last_step: StepTaken | None
    unsaved: dict[tuple[str, int], tuple[Rows, ...]] = field(default_factory=dict)
    """The rows of reports the engine has been given but the database has not yet committed
    (in flight, or a write that failed), by (kind, step or seq): a report sent again is
    written again from these, and never given to the engine twice."""
    writing: dict[tuple[str, int], asyncio.Future[None]] = field(default_factory=dict)
    """Writes of those rows in flight."""

    @property
    def next_seq(self) -> int:
        """The page's next press number: after every press given to the learner, committed
        or not yet."""
        unsaved = [n for kind, n in self.unsaved if kind == "press"]
        return max([*self.press_seqs, *unsaved], default=0) + 1

    def closing(
        self, participant_id: int, reason: str, end_time: float | None, *, advance_stage: bool
    ) -> Callable[[Session], str]:
        """End the run's engine now; the returned op records it (``close_run``: and moves
        the stage on)."""
        engine = self.engine
        finished = None if engine.ended else engine.end(end_time, reason)
        return partial(
            close_run,
            participant_id=participant_id,
            run_id=self.run_id,
            reason=reason,
            steps=engine.steps,
            goals=engine.goals,
            finished=finished.finished if finished else (),
            snapshot=engine.snapshot(),
            end_time=end_time,
            advance_stage=advance_stage,
        )

    def take_ordinal(self) -> int:
        """The place of the next event the engine is given, in the order the replay applies."""
        value = self.next_ordinal
        self.next_ordinal += 1
        return value

    async def commit_once(
        self, recorder: Recorder, key: tuple[str, int], take: Callable[[], tuple[Rows, ...]]
    ) -> tuple[Rows, ...]:
        """Commit a report's rows, once: the first time it comes, ``take`` gives it to the
        engine and builds its rows; sent again while they are being written, it waits for
        that write; sent again after a write that failed, its rows are written again. Returns
        once they are committed; raises if this write failed (the report is then not
        acknowledged, and the page sends it again)."""
        writing = self.writing.get(key)
        rows = self.unsaved.get(key)
        if writing is not None and rows is not None:
            await asyncio.shield(writing)
            return rows
        if rows is None:
            rows = self.unsaved[key] = take()
        writing = self.writing[key] = recorder.submit_rows(*rows)
        try:
            await asyncio.shield(writing)
        finally:
            del self.writing[key]
        del self.unsaved[key]
        return rows


def control_task(experiment: Experiment) -> TaskSpec:
    """The control period is on the map trained on (all conditions share one: Loop-Maze, or
    the experimenter's), continuing, with the pit when the study has one."""
    trained = TaskSpec.from_dict(experiment.conditions[0].run_spec["task"])
    return TaskSpec(
        map_name=trained.map_name,
        map_text=trained.map_text,
        pit=experiment.settings.get("instruction_variant") == "pit",
    )


def phase_spec(
    session: Session, participant: Participant, phase: str, settings: RunSettings
) -> tuple[RunSpec | ControlSpec, int | None]:
    """The typed spec of the participant's run of ``phase`` and its condition (training)."""
    experiment = session.get(Experiment, participant.experiment_id)
    assert experiment is not None
    if phase == "control":
        return ControlSpec(control_task(experiment), settings.control_goals), None
    if phase == "practice":
        practice = RunSpec.from_dict(experiment.settings["practice_run"])
        if settings.practice_steps is not None:
            practice = replace(
                practice, stop=replace(practice.stop, max_steps=settings.practice_steps)
            )
        return replace(practice, timing=settings.clock), None
    condition: Condition = assign_condition(session, participant)
    return replace(RunSpec.from_dict(condition.run_spec), timing=settings.clock), condition.id


@dataclass(frozen=True)
class RunSettings:
    """What the server's settings decide of a run it opens."""

    control_goals: int
    practice_steps: int | None
    """None: the experiment's own practice length (``agent.presets.PRACTICE_RUN``)."""
    clock: StudyClock


def open_run(
    session: Session,
    participant: Participant,
    settings: RunSettings,
    *,
    stage_just_begun: bool = False,
) -> OpenedRun:
    """The run of the participant's current stage: resumed from the log if it exists. A
    stage that has ``just begun`` (in this transaction) has no run yet to look for; were one
    there, the unique (participant, phase) constraint would refuse a second."""
    phase = participant.stage
    run = None
    if not stage_just_begun:
        run = session.scalar(
            select(Run).where(Run.participant_id == participant.id, Run.phase == phase)
        )
    if run is None:
        spec, condition_id = phase_spec(session, participant, phase, settings)
        run = Run(
            participant_id=participant.id,
            condition_id=condition_id,
            phase=phase,
            seed=secrets.randbits(31),
            run_spec=spec.to_dict(),
        )
        session.add(run)
        session.flush()
        record_event(session, participant, "run-opened", run_id=run.id, detail={"phase": phase})
        return rebuild(session, run, new=True)
    return rebuild(session, run)


def as_row(obj: Any) -> dict[str, Any]:
    return {c.key: getattr(obj, c.key) for c in obj.__mapper__.column_attrs}


def rebuild(session: Session, run: Run, *, new: bool = False) -> OpenedRun:
    """The replay driver: the logged events of ``run``, in their original order (a ``new``
    run, created in this transaction, has none to read)."""
    steps: Sequence[Step] = ()
    presses: Sequence[Press] = ()
    if not new:
        by_index = select(Step).where(Step.run_id == run.id).order_by(Step.index)
        steps = session.scalars(by_index).all()
        presses = session.scalars(select(Press).where(Press.run_id == run.id)).all()
    engine: LearnerEngine | ControlEngine
    outputs: list[StepTaken | RunFinished] = []
    spec = load_run_spec(run.run_spec)
    if isinstance(spec, ControlSpec):
        engine = ControlEngine(spec)
        outputs = [engine.move(s.action) for s in steps]
    else:
        events = events_from_log([as_row(s) for s in steps], [as_row(f) for f in presses])
        engine, outputs = replay_run(spec, run.seed, events)
    ordinals = [s.ordinal for s in steps] + [s.shown_ordinal or 0 for s in steps]
    ordinals += [f.ordinal or 0 for f in presses]
    taken = [o for o in outputs if isinstance(o, StepTaken)]
    return OpenedRun(
        run_id=run.id,
        phase=run.phase,
        spec=run.run_spec,
        seed=run.seed,
        engine=engine,
        next_ordinal=max(ordinals, default=-1) + 1,
        shown_steps={s.index for s in steps if s.shown_time is not None},
        press_seqs={f.seq for f in presses},
        last_step=taken[-1] if taken else None,
    )


# The hot path's statements, written by the recorder as one executemany per group commit.
# Run.steps and Run.goals are written once, when the run closes: the step rows are the log.
STEP_INSERT = insert(Step).inline()  # inline: no RETURNING of ids nobody reads
CREDIT_INSERT = insert(Credit).inline()
PRESS_INSERT = insert(Press).inline()
SHOWN_UPDATE = (
    update(Step)
    .where(
        Step.run_id == bindparam("b_run"),
        Step.index == bindparam("b_step"),
        Step.shown_time.is_(None),  # a report resent after a reconnect changes nothing
    )
    .values(
        shown_time=bindparam("b_time"),
        shown_server_time=bindparam("b_server_time"),
        shown_ordinal=bindparam("b_ordinal"),
    )
)


def step_rows(run_id: int, step: StepTaken, ordinal: int) -> tuple[Rows, ...]:
    return (
        Rows(STEP_INSERT, [step_row(run_id, step, ordinal, time.time())]),
        Rows(CREDIT_INSERT, credit_rows(run_id, step.finished)),
    )


def shown_rows(
    run_id: int, step: int, time_shown: float, ordinal: int, held_s: float = 0.0
) -> tuple[Rows, ...]:
    """The step's shown time; its server time is the report's arrival less ``held_s``, the
    time the page held it before sending."""
    row = {
        "b_run": run_id,
        "b_step": step,
        "b_time": time_shown,
        "b_server_time": time.time() - held_s,
        "b_ordinal": ordinal,
    }
    return (Rows(SHOWN_UPDATE, [row], order=1),)


def press_rows(run_id: int, **fields: Any) -> tuple[Rows, ...]:
    row = press_row(run_id, server_time=time.time(), **fields)
    return (Rows(PRESS_INSERT, [row]),)


def close_run(
    session: Session,
    participant_id: int,
    run_id: int,
    *,
    reason: str,
    steps: int,
    goals: int,
    finished: tuple[FinishedStep, ...],
    snapshot: dict[str, Any] | None,
    end_time: float | None,
    advance_stage: bool,
) -> str:
    """End the run; move the participant on (or mark them abandoned). Returns the stage."""
    credits = credit_rows(run_id, finished)
    if credits:
        session.execute(CREDIT_INSERT, credits)
    ended = (
        update(Run)
        .where(Run.id == run_id)
        .values(
            ended_at=utcnow(),
            end_reason=reason,
            steps=steps,
            goals=goals,
            final_snapshot=snapshot,
            end_participant_time=end_time,
        )
        .returning(Run.phase)
    )
    phase = session.execute(ended).scalar_one()  # one statement, no load of the run first
    participant = session.get(Participant, participant_id)
    assert participant is not None
    record_event(session, participant, "run-ended", run_id=run_id, detail={"reason": reason})
    if advance_stage:
        advance(session, participant, next_stage(phase))
    return participant.stage
