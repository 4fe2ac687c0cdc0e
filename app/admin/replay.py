"""Replay of any session's practice or training run on the admin page: played back from its
log through the one replay driver (``agent.replay``), with the robot, the presses as they
fell, the credit each gave, and Ĥ's greedy moves and the agent's values at every step.
Read-only; every viewing is in the audit log."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from fastapi import APIRouter, HTTPException, Request
from fastapi.responses import HTMLResponse
from sqlalchemy import select
from sqlalchemy.orm import Session

from agent.engine import RunSpec
from agent.gridworld import ACTIONS, make_task
from agent.replay import events_from_log, replay_frames
from app.admin.auth import CurrentAdmin, audit
from app.admin.common import client_ip
from app.live.protocol import grid_description
from app.live.runs import as_row
from app.routes.pages import templates
from app.services import RowId, SessionDep
from kermitbot.study.models import Credit, Participant, Press, Run, SessionEvent, Step

router = APIRouter(prefix="/admin")

REPLAYED_PHASES = ("practice", "training")


def run_or_404(db: Session, run_id: int) -> Run:
    run = db.get(Run, run_id)
    if run is None or run.phase not in REPLAYED_PHASES:
        raise HTTPException(status_code=404, detail=f"no practice or training run {run_id}")
    return run


def replay_data(db: Session, run: Run) -> dict[str, Any]:
    """Everything the replay page plays: the map, each step with the learner's Ĥ greedy
    moves and state values as it took it, the presses and the credits."""
    steps = db.scalars(select(Step).where(Step.run_id == run.id).order_by(Step.index)).all()
    presses = db.scalars(select(Press).where(Press.run_id == run.id).order_by(Press.seq)).all()
    pauses = db.scalars(
        select(SessionEvent)
        .where(SessionEvent.run_id == run.id, SessionEvent.kind.in_(("pause", "resume")))
        .order_by(SessionEvent.server_time, SessionEvent.id)
    ).all()
    spec = RunSpec.from_dict(run.run_spec)
    task = make_task(spec.task)
    events = events_from_log(
        [as_row(s) for s in steps], [as_row(p) for p in presses], [as_row(p) for p in pauses]
    )
    frames = []
    for taken, H, values in replay_frames(spec, run.seed, events):
        frames.append(
            {
                "step": taken.step,
                # the greedy move of Ĥ in each cell (ties: the first, as ACTIONS orders them)
                "greedy": [ACTIONS[int(a)] for a in H.argmax(axis=1)],
                "values": [round(float(v), 6) for v in values],
            }
        )
    credits: dict[int, list[list[float]]] = {}
    for c in db.scalars(select(Credit).where(Credit.run_id == run.id)):
        credits.setdefault(c.step_index, []).append([c.press_seq, round(c.share, 6)])
    return {
        "run": run.id,
        "phase": run.phase,
        "participant": run.participant_id,
        "algorithm": spec.learner.algorithm,
        "map": grid_description(task.grid, task.pit is not None),
        "cells": [list(c) for c in task.cells],
        "steps": [
            {
                "step": s.index,
                "prev": [s.x, s.y],
                "cell": [s.next_x, s.next_y],
                "action": ACTIONS[s.action],
                "goal": s.goal,
                "pit": s.pit,
                "shown_time": s.shown_time,
            }
            for s in steps
        ],
        "presses": [
            {"seq": p.seq, "value": p.value, "t": p.participant_time, "step": p.step_on_screen}
            for p in presses
        ],
        "credits": credits,
        "frames": frames,
        "focus": focus_losses(db, run, steps),
    }


def focus_losses(db: Session, run: Run, steps: Sequence[Step]) -> list[dict[str, Any]]:
    """Each time the run's page lost keyboard focus: the step on screen then (the last drawn
    before the loss; −1 before the first), and when the page lost it and got it back, on the
    participant's clock (``back`` is None if it never did)."""
    events = db.scalars(
        select(SessionEvent)
        .where(
            SessionEvent.run_id == run.id,
            SessionEvent.kind.in_(("focus-lost", "focus-back")),
        )
        .order_by(SessionEvent.server_time, SessionEvent.id)
    ).all()
    shown = [(s.shown_time, s.index) for s in steps if s.shown_time is not None]
    losses: list[dict[str, Any]] = []
    for event in events:
        t = event.participant_time
        if event.kind == "focus-lost" and t is not None:
            step = max((index for at, index in shown if at <= t), default=-1)
            losses.append({"step": step, "lost": t, "back": None})
        elif event.kind == "focus-back" and losses and losses[-1]["back"] is None:
            losses[-1]["back"] = t
    return losses


@router.get("/runs/{run_id}/replay", response_class=HTMLResponse)
def replay_page(
    request: Request, run_id: RowId, admin: CurrentAdmin, db: SessionDep
) -> HTMLResponse:
    run = run_or_404(db, run_id)
    participant = db.get(Participant, run.participant_id)
    audit(
        db,
        admin,
        "replay-viewed",
        participant.experiment_id if participant else None,
        client_ip(request),
        run_id=run.id,
    )
    db.commit()
    return templates.TemplateResponse(
        request, "admin/replay.html", {"admin": admin, "run": run, "participant": participant}
    )


@router.get("/api/runs/{run_id}/replay")
def replay_api(run_id: RowId, admin: CurrentAdmin, db: SessionDep) -> dict[str, Any]:
    return replay_data(db, run_or_404(db, run_id))
