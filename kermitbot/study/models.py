"""The schema: everything the analysis or an audit needs is here, nothing only in log files.

Times: ``*_at`` columns are timezone-aware wall-clock timestamps; ``server_time`` columns are
the server's epoch seconds (float, for latency audits); ``participant_time`` columns are on
the participant's own timeline (the browser's ``performance.timeOrigin + performance.now()``,
in seconds), which is what credit assignment uses.
"""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Any, ClassVar

from sqlalchemy import (
    JSON,
    Boolean,
    DateTime,
    Double,
    ForeignKey,
    Index,
    Integer,
    String,
    Text,
    UniqueConstraint,
    event,
)
from sqlalchemy.orm import DeclarativeBase, Mapped, Mapper, mapped_column, relationship


def utcnow() -> datetime:
    return datetime.now(UTC)


MAX_TEXT_CHARS = 4000
"""The longest text any ``Text`` column keeps (``String(n)`` columns keep ``n``)."""


class Base(DeclarativeBase):
    type_annotation_map: ClassVar[dict[Any, Any]] = {dict[str, Any]: JSON, list[Any]: JSON}


@event.listens_for(Base, "before_insert", propagate=True)
@event.listens_for(Base, "before_update", propagate=True)
def cap_strings(_: Mapper[Any], __: Any, row: Base) -> None:
    """Every string a row stores is cut to its column's length: nothing anyone sends (a user
    agent, a user name, an answer) is ever stored beyond it, on any database."""
    for column in row.__table__.columns:
        value = getattr(row, column.key, None)
        if not isinstance(value, str):
            continue
        limit = getattr(column.type, "length", None)
        if limit is None and isinstance(column.type, Text):
            limit = MAX_TEXT_CHARS
        if limit is not None and len(value) > limit:
            setattr(row, column.key, value[:limit])


class ServerKey(Base):
    """Secrets the server makes for itself on first start (e.g. the worker-id hash key)."""

    __tablename__ = "server_keys"
    name: Mapped[str] = mapped_column(String(64), primary_key=True)
    value: Mapped[str] = mapped_column(String(256))
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)


class Experiment(Base):
    __tablename__ = "experiments"
    id: Mapped[int] = mapped_column(primary_key=True)
    slug: Mapped[str] = mapped_column(String(64), unique=True)
    name: Mapped[str] = mapped_column(String(200))
    study: Mapped[str] = mapped_column(String(64), index=True)
    """Experiments of one study share participants' exclusion: one person, one experiment."""
    preset: Mapped[str | None] = mapped_column(String(64))
    status: Mapped[str] = mapped_column(String(16), default="open")  # open, paused, closed
    completion_code: Mapped[str] = mapped_column(String(64))
    completion_url: Mapped[str | None] = mapped_column(String(500))
    settings: Mapped[dict[str, Any]] = mapped_column(default=dict)
    """Experiment-wide choices (instruction variant, practice run spec) as plain data."""
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)
    conditions: Mapped[list[Condition]] = relationship(
        back_populates="experiment", order_by="Condition.id"
    )


class Condition(Base):
    __tablename__ = "conditions"
    id: Mapped[int] = mapped_column(primary_key=True)
    experiment_id: Mapped[int] = mapped_column(ForeignKey("experiments.id"), index=True)
    name: Mapped[str] = mapped_column(String(64))
    algorithm: Mapped[str] = mapped_column(String(16))
    gamma: Mapped[float] = mapped_column(Double)
    episodic: Mapped[bool] = mapped_column(Boolean)
    map_name: Mapped[str] = mapped_column(String(64))
    pit: Mapped[bool] = mapped_column(Boolean)
    max_steps: Mapped[int] = mapped_column(Integer)
    max_goals: Mapped[int | None] = mapped_column(Integer)
    instruction_variant: Mapped[str] = mapped_column(String(32))
    target_participants: Mapped[int] = mapped_column(Integer, default=25)
    run_spec: Mapped[dict[str, Any]] = mapped_column()
    """The whole ``agent.engine.RunSpec`` (task, every learner parameter, stop rule)."""
    experiment: Mapped[Experiment] = relationship(back_populates="conditions")
    __table_args__ = (UniqueConstraint("experiment_id", "name"),)


class Participant(Base):
    __tablename__ = "participants"
    id: Mapped[int] = mapped_column(primary_key=True)
    token: Mapped[str] = mapped_column(String(64), unique=True)
    experiment_id: Mapped[int] = mapped_column(ForeignKey("experiments.id"), index=True)
    condition_id: Mapped[int | None] = mapped_column(ForeignKey("conditions.id"), index=True)
    platform: Mapped[str] = mapped_column(String(16))  # prolific, mturk, direct, simulated
    prolific_pid: Mapped[str | None] = mapped_column(String(128))
    study_id: Mapped[str | None] = mapped_column(String(128))
    session_id: Mapped[str | None] = mapped_column(String(128))
    worker_id: Mapped[str | None] = mapped_column(String(128))
    assignment_id: Mapped[str | None] = mapped_column(String(128))
    hit_id: Mapped[str | None] = mapped_column(String(128))
    turk_submit_to: Mapped[str | None] = mapped_column(String(500))
    worker_hash: Mapped[str | None] = mapped_column(String(64), index=True)
    """Keyed hash (HMAC-SHA256) of platform + worker id, for repeat detection."""
    url_params: Mapped[dict[str, Any]] = mapped_column(default=dict)
    user_agent: Mapped[str | None] = mapped_column(Text)
    stage: Mapped[str] = mapped_column(String(16), default="consent")
    """consent → instructions → control → practice → training → survey → complete;
    or abandoned."""
    simulated: Mapped[bool] = mapped_column(Boolean, default=False)
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)
    consented_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True))
    consent_version: Mapped[int | None] = mapped_column(Integer)
    """The version of the experiment's consent text the participant agreed to."""
    consent_sha256: Mapped[str | None] = mapped_column(String(64))
    """The SHA-256 of that text exactly as the page showed it (``app.consent``)."""
    completed_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True))
    last_seen_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True))


class Refusal(Base):
    """Someone who could not take part (repeat worker, paused experiment …), as recorded."""

    __tablename__ = "refusals"
    id: Mapped[int] = mapped_column(primary_key=True)
    experiment_id: Mapped[int | None] = mapped_column(ForeignKey("experiments.id"), index=True)
    participant_id: Mapped[int | None] = mapped_column(ForeignKey("participants.id"))
    reason: Mapped[str] = mapped_column(String(64))
    worker_hash: Mapped[str | None] = mapped_column(String(64))
    url_params: Mapped[dict[str, Any]] = mapped_column(default=dict)
    user_agent: Mapped[str | None] = mapped_column(Text)
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)


class Assignment(Base):
    """One balanced-assignment decision, with its inputs, so it can be audited."""

    __tablename__ = "assignments"
    id: Mapped[int] = mapped_column(primary_key=True)
    participant_id: Mapped[int] = mapped_column(ForeignKey("participants.id"), index=True)
    experiment_id: Mapped[int] = mapped_column(ForeignKey("experiments.id"), index=True)
    condition_id: Mapped[int] = mapped_column(ForeignKey("conditions.id"))
    counts: Mapped[dict[str, Any]] = mapped_column()
    """Active + completed participants per condition name when the decision was made."""
    candidates: Mapped[list[Any]] = mapped_column()
    seed: Mapped[int] = mapped_column(Integer)
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)
    released_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True))


class Run(Base):
    __tablename__ = "runs"
    id: Mapped[int] = mapped_column(primary_key=True)
    participant_id: Mapped[int] = mapped_column(ForeignKey("participants.id"), index=True)
    condition_id: Mapped[int | None] = mapped_column(ForeignKey("conditions.id"))
    phase: Mapped[str] = mapped_column(String(16))  # control, practice, training
    seed: Mapped[int] = mapped_column(Integer)
    run_spec: Mapped[dict[str, Any]] = mapped_column()
    started_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)
    ended_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True))
    end_reason: Mapped[str | None] = mapped_column(String(32))
    steps: Mapped[int] = mapped_column(Integer, default=0)
    goals: Mapped[int] = mapped_column(Integer, default=0)
    end_participant_time: Mapped[float | None] = mapped_column(Double)
    final_snapshot: Mapped[dict[str, Any] | None] = mapped_column(JSON)
    __table_args__ = (UniqueConstraint("participant_id", "phase"),)


class Step(Base):
    __tablename__ = "steps"
    id: Mapped[int] = mapped_column(primary_key=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id"))
    index: Mapped[int] = mapped_column(Integer)
    episode: Mapped[int] = mapped_column(Integer)
    x: Mapped[int] = mapped_column(Integer)
    y: Mapped[int] = mapped_column(Integer)
    action: Mapped[int] = mapped_column(Integer)
    next_x: Mapped[int] = mapped_column(Integer)
    next_y: Mapped[int] = mapped_column(Integer)
    goal: Mapped[bool] = mapped_column(Boolean)
    pit: Mapped[bool] = mapped_column(Boolean)
    td_updates: Mapped[int] = mapped_column(Integer)
    ordinal: Mapped[int] = mapped_column(Integer)
    """Position of the step's "due" event among the run's engine events (replay order)."""
    server_time: Mapped[float] = mapped_column(Double)
    participant_now: Mapped[float | None] = mapped_column(Double)
    """The driver's estimate of the participant's clock when the step was due (replay input)."""
    shown_time: Mapped[float | None] = mapped_column(Double)
    """Participant time of the frame that drew the step."""
    shown_server_time: Mapped[float | None] = mapped_column(Double)
    shown_ordinal: Mapped[int | None] = mapped_column(Integer)
    __table_args__ = (UniqueConstraint("run_id", "index"),)


class Press(Base):
    __tablename__ = "presses"
    id: Mapped[int] = mapped_column(primary_key=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id"))
    seq: Mapped[int] = mapped_column(Integer)
    value: Mapped[float] = mapped_column(Double)
    key: Mapped[str] = mapped_column(String(16))
    """What the participant's layout typed (``KeyboardEvent.key``)."""
    code: Mapped[str | None] = mapped_column(String(32))
    """The physical key (``KeyboardEvent.code``); None for presses stored before it was."""
    participant_time: Mapped[float] = mapped_column(Double)
    server_time: Mapped[float] = mapped_column(Double)
    step_on_screen: Mapped[int] = mapped_column(Integer)
    auto_repeat: Mapped[bool] = mapped_column(Boolean, default=False)
    """Held-key repeats are recorded but never credited."""
    ordinal: Mapped[int | None] = mapped_column(Integer)
    """Position among the run's engine events; None for presses never given to the learner
    (auto-repeats, presses after the run ended)."""
    __table_args__ = (UniqueConstraint("run_id", "seq"),)


class Credit(Base):
    """The share of one key press credited to one step (shares of a press sum to ≤ 1)."""

    __tablename__ = "credits"
    id: Mapped[int] = mapped_column(primary_key=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id"))
    press_seq: Mapped[int] = mapped_column(Integer)
    step_index: Mapped[int] = mapped_column(Integer)
    share: Mapped[float] = mapped_column(Double)
    __table_args__ = (Index("ix_credits_run_step", "run_id", "step_index"),)


class Bonus(Base):
    """What a participant earned under their experiment's bonus rule
    (``kermitbot.study.bonuses``): final once their condition is complete (a rank can
    change until then); an amount of "0.00" means they did not earn it."""

    __tablename__ = "bonuses"
    participant_id: Mapped[int] = mapped_column(ForeignKey("participants.id"), primary_key=True)
    experiment_id: Mapped[int] = mapped_column(ForeignKey("experiments.id"), index=True)
    condition_id: Mapped[int] = mapped_column(ForeignKey("conditions.id"))
    rule_version: Mapped[str] = mapped_column(String(12))
    amount: Mapped[str] = mapped_column(String(16))
    currency: Mapped[str] = mapped_column(String(3))
    goals: Mapped[int] = mapped_column(Integer)
    final: Mapped[bool] = mapped_column(Boolean)
    computed_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)


class SessionEvent(Base):
    """Connection and page events: connect, disconnect, hidden, visible, pause, resume,
    consent, instruction pages, protocol errors …"""

    __tablename__ = "session_events"
    id: Mapped[int] = mapped_column(primary_key=True)
    participant_id: Mapped[int] = mapped_column(ForeignKey("participants.id"), index=True)
    run_id: Mapped[int | None] = mapped_column(ForeignKey("runs.id"))
    kind: Mapped[str] = mapped_column(String(32))
    server_time: Mapped[float] = mapped_column(Double)
    participant_time: Mapped[float | None] = mapped_column(Double)
    detail: Mapped[dict[str, Any]] = mapped_column(default=dict)


class SurveyAnswer(Base):
    __tablename__ = "survey_answers"
    id: Mapped[int] = mapped_column(primary_key=True)
    participant_id: Mapped[int] = mapped_column(ForeignKey("participants.id"), index=True)
    question: Mapped[str] = mapped_column(String(64))
    answer: Mapped[str] = mapped_column(Text)
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)


class AdminUser(Base):
    __tablename__ = "admin_users"
    id: Mapped[int] = mapped_column(primary_key=True)
    username: Mapped[str] = mapped_column(String(64), unique=True)
    password_hash: Mapped[str] = mapped_column(String(256))
    """argon2id, via argon2-cffi."""
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)
    last_login_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True))


class AdminSession(Base):
    """A logged-in admin's session, held in the database: the cookie carries only a random
    secret, whose SHA-256 is ``id``, so a session can be listed, expires, and ends for good
    at logout or when revoked."""

    __tablename__ = "admin_sessions"
    id: Mapped[str] = mapped_column(String(64), primary_key=True)
    admin_id: Mapped[int] = mapped_column(ForeignKey("admin_users.id"), index=True)
    csrf: Mapped[str] = mapped_column(String(64))
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)
    expires_at: Mapped[float] = mapped_column(Double)
    """Unix time."""
    last_seen_at: Mapped[float] = mapped_column(Double)
    ip: Mapped[str | None] = mapped_column(String(64))
    user_agent: Mapped[str | None] = mapped_column(String(256))
    ended_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True))
    """Set at logout or revocation: the session is over, whatever its expiry."""


class AuditEntry(Base):
    """Every admin action (and every login attempt), for accountability."""

    __tablename__ = "audit_log"
    id: Mapped[int] = mapped_column(primary_key=True)
    admin_id: Mapped[int | None] = mapped_column(ForeignKey("admin_users.id"))
    action: Mapped[str] = mapped_column(String(64))
    experiment_id: Mapped[int | None] = mapped_column(Integer)
    detail: Mapped[dict[str, Any]] = mapped_column(default=dict)
    ip: Mapped[str | None] = mapped_column(String(64))
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)


class SessionLease(Base):
    """Which server process owns a participant's live session (its control, practice and
    training runs), until when. A process takes the lease when the participant connects and
    renews it while the socket is open; when the process dies the lease lapses and any other
    process sharing the database may take the session over, rebuilding it from the log."""

    __tablename__ = "session_leases"
    participant_id: Mapped[int] = mapped_column(ForeignKey("participants.id"), primary_key=True)
    owner: Mapped[str] = mapped_column(String(96))
    """The owning process: host, pid and a random part, made at its start."""
    expires_at: Mapped[float] = mapped_column(Double)
    """Unix time (the servers' clocks must agree to well within the lease's length)."""
    epoch: Mapped[int] = mapped_column(Integer, default=1)
    """Incremented at every change of owner."""


class Throttle(Base):
    """A count of events under a key (an address entering an experiment, a login name) in
    the current fixed window: the limits shared by every server process on the database."""

    __tablename__ = "throttles"
    key: Mapped[str] = mapped_column(String(160), primary_key=True)
    window_start: Mapped[float] = mapped_column(Double)
    """Unix time the window began (a multiple of its length)."""
    count: Mapped[int] = mapped_column(Integer)
