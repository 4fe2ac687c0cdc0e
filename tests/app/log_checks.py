"""Checks shared by the crash, failover and latency tests: what clients were told is what the
log holds, and a replay of the log gives the same learner and the same credits."""

from __future__ import annotations

from sqlalchemy import select
from sqlalchemy.orm import Session

from agent.engine import LearnerEngine, RunFinished, StepTaken
from agent.replay import credits_of, replay_log
from app.live.runs import as_row, rebuild
from kermitbot.clients.bots import BotResult
from kermitbot.study.models import Credit, Participant, Press, Run, SessionEvent, Step


def stored_credits(session: Session, run: Run) -> dict[tuple[int, int], float]:
    """{(press seq, step): share} as the live server stored them."""
    rows = session.scalars(select(Credit).where(Credit.run_id == run.id))
    return {(c.press_seq, c.step_index): c.share for c in rows}


def replay_stored(
    session: Session, run: Run
) -> tuple[LearnerEngine, list[StepTaken | RunFinished]]:
    """A fresh replay of a finished run from its logged rows, its pauses included
    (``agent.replay.replay_log``)."""
    steps = session.scalars(select(Step).where(Step.run_id == run.id).order_by(Step.index))
    presses = session.scalars(select(Press).where(Press.run_id == run.id))
    pauses = session.scalars(
        select(SessionEvent)
        .where(SessionEvent.run_id == run.id, SessionEvent.kind.in_(("pause", "resume")))
        .order_by(SessionEvent.server_time, SessionEvent.id)
    )
    rows = [as_row(s) for s in steps], [as_row(f) for f in presses]
    pause_rows = [as_row(p) for p in pauses]
    return replay_log(run.run_spec, run.seed, *rows, run.end_participant_time, pause_rows)


def replayed_credits(session: Session, run: Run) -> dict[tuple[int, int], float]:
    """{(press seq, step): share} from a fresh replay of the run's logged events."""
    return credits_of(replay_stored(session, run)[1])


def assert_nothing_lost(session: Session, result: BotResult, training_steps: int) -> None:
    """Every press and "shown" report acknowledged to the bot is stored; the training run has
    each step exactly once and finished; the final learner equals a fresh replay of the log."""
    participant = session.scalar(select(Participant).where(Participant.token == result.token))
    assert participant is not None and participant.stage == "complete"
    runs = {
        r.phase: r for r in session.scalars(select(Run).where(Run.participant_id == participant.id))
    }
    stored_presses = {
        f.seq
        for f in session.scalars(
            select(Press).where(Press.run_id.in_([r.id for r in runs.values()]))
        )
    }
    shown = {
        (phase, s.index)
        for phase, run in runs.items()
        for s in session.scalars(
            select(Step).where(Step.run_id == run.id, Step.shown_time.is_not(None))
        )
    }
    for key in result.acknowledged:  # nothing acknowledged is missing
        kind, *rest = key.split(":")
        if kind == "press":
            assert int(rest[0]) in stored_presses, key
        else:
            assert (rest[0], int(rest[1])) in shown, key
    training = runs["training"]
    indexes = session.scalars(
        select(Step.index).where(Step.run_id == training.id).order_by(Step.index)
    ).all()
    assert list(indexes) == list(range(training_steps)) and training.end_reason == "steps"
    opened = rebuild(session, training)
    assert isinstance(opened.engine, LearnerEngine)
    opened.engine.end(training.end_participant_time)
    assert training.final_snapshot is not None
    assert opened.engine.learner.snapshot()["weights"] == training.final_snapshot["weights"]
    assert opened.engine.learner.snapshot()["planner"] == training.final_snapshot["planner"]
    assert replayed_credits(session, training) == stored_credits(session, training)
