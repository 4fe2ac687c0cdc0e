"""What the live monitor shows: counts per condition against targets, active sessions,
recent errors and refusals."""

from __future__ import annotations

import time
from collections import Counter
from typing import Any

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from app.flow import DONE_STAGES
from app.live.manager import SessionManager
from app.live.participant import DISCONNECTED, HIDDEN, NOT_STARTED, UNFOCUSED
from kermitbot.study.models import Condition, Experiment, Participant, Refusal, SessionEvent


def condition_counts(db: Session, experiment: Experiment) -> list[dict[str, Any]]:
    rows = db.execute(
        select(Participant.condition_id, Participant.stage, func.count())
        .where(Participant.experiment_id == experiment.id)
        .group_by(Participant.condition_id, Participant.stage)
    ).all()
    by_condition: dict[int | None, Counter[str]] = {}
    for condition_id, stage, count in rows:
        by_condition.setdefault(condition_id, Counter())[stage] += count
    result = []
    for c in db.scalars(
        select(Condition).where(Condition.experiment_id == experiment.id).order_by(Condition.id)
    ):
        stages = by_condition.get(c.id, Counter())
        result.append(
            {
                "name": c.name,
                "target": c.target_participants,
                "assigned": sum(stages.values()),
                "active": stages["training"],
                "completed": sum(stages[s] for s in DONE_STAGES),
                "abandoned": stages["abandoned"],
            }
        )
    waiting = by_condition.get(None, Counter())
    before = {"name": "(before training)", "target": None, "active": None, "completed": None}
    assigned = sum(v for k, v in waiting.items() if k != "abandoned")
    result.append({**before, "assigned": assigned, "abandoned": waiting["abandoned"]})
    return result


def run_state(reasons: set[str]) -> str:
    """Whether the run steps, and if not, why (the first reason a participant can act on)."""
    if DISCONNECTED in reasons:
        return "paused: page disconnected"
    if HIDDEN in reasons:
        return "paused: page hidden"
    if UNFOCUSED in reasons:
        return "paused: page without keyboard focus"
    if NOT_STARTED in reasons:
        return "waiting for Start"
    if reasons:
        return "paused"
    return "stepping"


def active_sessions(
    manager: SessionManager, experiment_id: int, participants: dict[int, Participant]
) -> list[dict[str, Any]]:
    result = []
    for pid, live in manager.sessions.items():
        p = participants.get(pid)
        if p is None or p.experiment_id != experiment_id or live.run is None:
            continue
        engine = live.run.engine
        steps = engine.steps
        presses = len(live.run.press_seqs)
        result.append(
            {
                "participant_id": pid,
                "phase": live.phase,
                "step": steps,
                "goals": engine.goals,
                "steps_left": engine.steps_left,
                "feedback_per_100_steps": round(100.0 * presses / steps, 1) if steps else 0.0,
                "run_state": run_state(live.pause_reasons),
                "socket": "connected" if live.channel.ws is not None else "disconnected",
                "rtt_ms": live.rtt_ms,
            }
        )
    return sorted(result, key=lambda r: r["participant_id"])


def recent_errors(db: Session, experiment_id: int, limit: int = 20) -> list[dict[str, Any]]:
    rows = db.execute(
        select(SessionEvent.participant_id, SessionEvent.server_time, SessionEvent.detail)
        .join(Participant, Participant.id == SessionEvent.participant_id)
        .where(Participant.experiment_id == experiment_id, SessionEvent.kind == "protocol-error")
        .order_by(SessionEvent.id.desc())
        .limit(limit)
    ).all()
    return [
        {
            "participant_id": pid,
            "ago_s": round(time.time() - t, 1),
            "code": d.get("code"),
            "message": d.get("message"),
        }
        for pid, t, d in rows
    ]


def recent_refusals(db: Session, experiment_id: int, limit: int = 20) -> list[dict[str, Any]]:
    rows = db.scalars(
        select(Refusal)
        .where(Refusal.experiment_id == experiment_id)
        .order_by(Refusal.id.desc())
        .limit(limit)
    ).all()
    return [
        {
            "when": r.created_at.isoformat(timespec="seconds"),
            "reason": r.reason,
            "participant_id": r.participant_id,
        }
        for r in rows
    ]


def monitor(db: Session, manager: SessionManager, experiment: Experiment) -> dict[str, Any]:
    live_ids = list(manager.sessions)
    participants = (
        {p.id: p for p in db.scalars(select(Participant).where(Participant.id.in_(live_ids)))}
        if live_ids
        else {}
    )
    return {
        "status": experiment.status,
        "conditions": condition_counts(db, experiment),
        "sessions": active_sessions(manager, experiment.id, participants),
        "errors": recent_errors(db, experiment.id),
        "refusals": recent_refusals(db, experiment.id),
    }
