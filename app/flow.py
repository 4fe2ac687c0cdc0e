"""A participant's journey: entry from a recruitment link, stages, balanced assignment.

Stages: consent → instructions → control → practice → training → survey → complete, or
abandoned. Every decision (admission, refusal, assignment) is recorded.
"""

from __future__ import annotations

import hashlib
import hmac
import json
import random
import secrets
import time
from dataclasses import dataclass
from typing import Any

from sqlalchemy import func, insert, select
from sqlalchemy.orm import Session

from app.attempt_limits import allow, throttle_key
from app.live.recorder import Rows
from app.server_keys import server_key
from kermitbot.study.assignment import balanced_choice
from kermitbot.study.models import (
    Assignment,
    Condition,
    Experiment,
    Participant,
    Refusal,
    SessionEvent,
    utcnow,
)

STAGES = ("consent", "instructions", "control", "practice", "training", "survey", "complete")
"""A participant's way through a study, in order (``advance``: one stage at a time);
"abandoned" ends it early."""
LIVE_STAGES = STAGES[2:5]
"""The stages with a run on the websocket: the control period, practice and training."""
DONE_STAGES = STAGES[5:]
"""Trained: the participant counts as completed."""


def next_stage(stage: str) -> str:
    return STAGES[STAGES.index(stage) + 1]


PROLIFIC_KEYS = ("PROLIFIC_PID", "STUDY_ID", "SESSION_ID")
MTURK_KEYS = ("workerId", "assignmentId", "hitId", "turkSubmitTo")
MTURK_PREVIEW = "ASSIGNMENT_ID_NOT_AVAILABLE"
MAX_PARAM_LENGTH = 128
MAX_PARAMS = 32
"""A study link's parameters kept: this many, each key and value cut at ``MAX_PARAM_LENGTH``."""


def new_token() -> str:
    """A participant's capability: 192 random bits, URL-safe."""
    return secrets.token_urlsafe(24)


def hash_key(session: Session, configured: str) -> str:
    return server_key(session, "worker_hash", configured)


def worker_hash(key: str, platform: str, worker_id: str) -> str:
    message = f"{platform}:{worker_id}".encode()
    return hmac.new(key.encode(), message, hashlib.sha256).hexdigest()


@dataclass(frozen=True)
class Identity:
    platform: str
    worker_id: str | None
    fields: dict[str, str | None]
    preview: bool = False


def identify(params: dict[str, str]) -> Identity:
    """Which platform sent this participant, from the URL parameters as received."""
    if params.get("PROLIFIC_PID"):
        return Identity(
            "prolific",
            params["PROLIFIC_PID"],
            {
                "prolific_pid": params["PROLIFIC_PID"],
                "study_id": params.get("STUDY_ID"),
                "session_id": params.get("SESSION_ID"),
            },
        )
    if params.get("assignmentId") == MTURK_PREVIEW:
        return Identity("mturk", None, {}, preview=True)
    if params.get("workerId"):
        return Identity(
            "mturk",
            params["workerId"],
            {
                "worker_id": params["workerId"],
                "assignment_id": params.get("assignmentId"),
                "hit_id": params.get("hitId"),
                "turk_submit_to": params.get("turkSubmitTo"),
            },
        )
    return Identity("direct", None, {})


@dataclass(frozen=True)
class Entry:
    """What the entry link leads to: a participant's page, or a polite refusal."""

    participant: Participant | None
    refusal: str | None = None  # unknown, paused, closed, preview, repeat, other-experiment


def refuse(
    session: Session,
    experiment: Experiment | None,
    reason: str,
    params: dict[str, str],
    user_agent: str | None,
    hashed: str | None = None,
    participant: Participant | None = None,
) -> Entry:
    session.add(
        Refusal(
            experiment_id=experiment.id if experiment else None,
            participant_id=participant.id if participant else None,
            reason=reason,
            worker_hash=hashed,
            url_params=params,
            user_agent=user_agent,
        )
    )
    return Entry(None, reason)


@dataclass(frozen=True)
class NewcomerLimit:
    """How many new participants one address may start in one experiment per window."""

    per_window: int
    window_s: float


def enter_study(
    session: Session,
    experiment: Experiment,
    params: dict[str, str],
    user_agent: str | None,
    secret_key: str,
    resume_token: str | None = None,
    address: str | None = None,
    newcomers: NewcomerLimit | None = None,
) -> Entry:
    """Admit, resume or refuse someone arriving by ``experiment``'s recruitment link.

    A returning worker (the same worker id) is resumed only with something that only their
    own first visit had: the cookie it set (``resume_token``), or the same Prolific
    ``SESSION_ID`` or MTurk ``assignmentId``; a worker id alone is refused
    (``identity-unconfirmed``), so that knowing someone's id does not give their session.
    A new participant counts against ``newcomers`` for their ``address``."""
    kept = list(params.items())[:MAX_PARAMS]
    params = {k[:MAX_PARAM_LENGTH]: v[:MAX_PARAM_LENGTH] for k, v in kept}
    identity = identify(params)
    if identity.preview:
        return Entry(None, "preview")
    hashed = None
    if identity.worker_id:
        hashed = worker_hash(hash_key(session, secret_key), identity.platform, identity.worker_id)
        earlier = session.scalars(
            select(Participant).where(Participant.worker_hash == hashed).order_by(Participant.id)
        ).all()
        same = [p for p in earlier if p.experiment_id == experiment.id]
        others = [
            p
            for p in earlier
            if p.experiment_id != experiment.id
            and session.get(Experiment, p.experiment_id).study == experiment.study  # type: ignore[union-attr]
        ]
        if others:
            return refuse(
                session, experiment, "other-experiment", params, user_agent, hashed, others[0]
            )
        if same:
            finished = same[0].stage in ("complete", "abandoned")  # refused as a repeat
            if not finished and not confirms(same[0], params, resume_token):
                return refuse(
                    session, experiment, "identity-unconfirmed", params, user_agent, hashed, same[0]
                )
            return resume(session, experiment, same[0], params, user_agent, hashed)
    elif resume_token:
        existing = session.scalar(select(Participant).where(Participant.token == resume_token))
        if existing is not None and existing.experiment_id == experiment.id:
            return resume(session, experiment, existing, params, user_agent, None)
    if experiment.status != "open":
        return refuse(session, experiment, experiment.status, params, user_agent, hashed)
    if newcomers is not None and address is not None:
        key = throttle_key("enter", str(experiment.id), address)
        if not allow(session, key, newcomers.per_window, newcomers.window_s, time.time()):
            return refuse(session, experiment, "rate-limited", params, user_agent, hashed)
    participant = Participant(
        token=new_token(),
        experiment_id=experiment.id,
        platform=identity.platform,
        worker_hash=hashed,
        url_params=params,
        user_agent=user_agent,
        stage="consent",
        last_seen_at=utcnow(),
        **identity.fields,
    )
    session.add(participant)
    session.flush()
    record_event(session, participant, "entered", detail={"params": params})
    return Entry(participant)


def confirms(participant: Participant, params: dict[str, str], resume_token: str | None) -> bool:
    """Whether a returning visit shows what the participant's first visit had: its cookie,
    or the platform's id of this very session (Prolific) or assignment (MTurk)."""
    if resume_token is not None and hmac.compare_digest(resume_token, participant.token):
        return True
    session_id, assignment_id = params.get("SESSION_ID"), params.get("assignmentId")
    if participant.platform == "prolific" and session_id and participant.session_id:
        return hmac.compare_digest(session_id, participant.session_id)
    if participant.platform == "mturk" and assignment_id and participant.assignment_id:
        return hmac.compare_digest(assignment_id, participant.assignment_id)
    return False


def resume(
    session: Session,
    experiment: Experiment,
    participant: Participant,
    params: dict[str, str],
    user_agent: str | None,
    hashed: str | None,
) -> Entry:
    if participant.stage in ("complete", "abandoned"):
        return refuse(session, experiment, "repeat", params, user_agent, hashed, participant)
    record_event(session, participant, "returned", detail={"params": params})
    participant.last_seen_at = utcnow()
    return Entry(participant)


def event_row(
    participant_id: int,
    kind: str,
    *,
    run_id: int | None = None,
    participant_time: float | None = None,
    detail: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """A session event's column values, stamped now."""
    return {
        "participant_id": participant_id,
        "run_id": run_id,
        "kind": kind,
        "server_time": time.time(),
        "participant_time": participant_time,
        "detail": detail or {},
    }


def record_event(session: Session, participant: Participant, kind: str, **fields: Any) -> None:
    """Add a session event to the transaction (``fields`` as for ``event_row``)."""
    session.add(SessionEvent(**event_row(participant.id, kind, **fields)))


EVENT_INSERT = insert(SessionEvent).inline()


def event_rows(participant_id: int, kind: str, **fields: Any) -> tuple[Rows, ...]:
    """The same row for the recorder's hot-path lane (no ORM session, no query for the
    participant): what the live driver records of a connection. ``detail`` is serialised
    here as the JSON column would serialise it (``json.dumps``), since the lane hands values
    to the driver as they are."""
    row = event_row(participant_id, kind, **fields)
    row["detail"] = json.dumps(row["detail"])
    return (Rows(EVENT_INSERT, [row]),)


def advance(session: Session, participant: Participant, to: str) -> None:
    """Move to stage ``to``; only forward, one stage at a time."""
    current = STAGES.index(participant.stage) if participant.stage in STAGES else -1
    if to not in STAGES or STAGES.index(to) != current + 1:
        raise ValueError(f"cannot go from {participant.stage} to {to}")
    participant.stage = to
    if to == "complete":
        participant.completed_at = utcnow()
    record_event(session, participant, "stage", detail={"stage": to})


def assign_condition(session: Session, participant: Participant) -> Condition:
    """Balanced assignment: the condition with fewest active + completed participants,
    at random among ties; the decision and its inputs are recorded."""
    if participant.condition_id is not None:
        condition = session.get(Condition, participant.condition_id)
        assert condition is not None
        return condition
    conditions = session.scalars(
        select(Condition)
        .where(Condition.experiment_id == participant.experiment_id)
        .order_by(Condition.id)
    ).all()
    taken = dict(
        session.execute(
            select(Assignment.condition_id, func.count())
            .where(Assignment.experiment_id == participant.experiment_id)
            .where(Assignment.released_at.is_(None))
            .group_by(Assignment.condition_id)
        ).all()
    )
    counts = {c.name: int(taken.get(c.id, 0)) for c in conditions}
    seed = secrets.randbits(31)
    chosen, candidates = balanced_choice(conditions, counts, random.Random(seed).randrange)
    session.add(
        Assignment(
            participant_id=participant.id,
            experiment_id=participant.experiment_id,
            condition_id=chosen.id,
            counts=counts,
            candidates=[c.name for c in candidates],
            seed=seed,
        )
    )
    participant.condition_id = chosen.id
    record_event(session, participant, "assigned", detail={"condition": chosen.name})
    return chosen


def release_assignment(session: Session, participant: Participant) -> None:
    for assignment in session.scalars(
        select(Assignment)
        .where(Assignment.participant_id == participant.id)
        .where(Assignment.released_at.is_(None))
    ):
        assignment.released_at = utcnow()
