"""Watching a participant's session live, read-only."""

from __future__ import annotations

import asyncio
from typing import Any

from fastapi import APIRouter, HTTPException, Request, WebSocket
from fastapi.responses import HTMLResponse
from sqlalchemy import select
from sqlalchemy.orm import Session

from agent.engine import RunSpec
from agent.gridworld import make_task
from app.admin.auth import COOKIE, CurrentAdmin, live_session
from app.flow import DONE_STAGES
from app.live.protocol import CloseCode, grid_description, page_constants
from app.origins import origin_allowed
from app.routes.pages import templates
from app.services import RowId, Services, SessionDep
from kermitbot.study.models import Experiment, Participant, Run, Step
from kermitbot.study.press_keys import keys_of

router = APIRouter(prefix="/admin")
NOT_YET = object()


@router.get("/watch/{participant_id}", response_class=HTMLResponse)
def watch_page(
    request: Request, participant_id: RowId, admin: CurrentAdmin, db: SessionDep
) -> HTMLResponse:
    participant = db.get(Participant, participant_id)
    if participant is None:
        raise HTTPException(status_code=404, detail="no such participant")
    experiment = db.get(Experiment, participant.experiment_id)
    assert experiment is not None
    context = {
        "admin": admin,
        "participant": participant,
        "protocol": page_constants(),
        "keys": keys_of(experiment.settings),
    }
    return templates.TemplateResponse(request, "admin/watch.html", context)


@router.websocket("/ws/watch/{participant_id}")
async def watch_socket(websocket: WebSocket, participant_id: RowId) -> None:
    """Read-only: the participant's grid, moves and key presses as they happen."""
    services: Services = websocket.app.state.services
    if not origin_allowed(websocket, services.settings):
        await websocket.close(code=CloseCode.FORBIDDEN_ORIGIN)
        return
    with services.db.session() as db:
        admin = live_session(db, websocket.cookies.get(COOKIE, ""))
    await websocket.accept()
    if admin is None:
        await websocket.send_json(
            {"type": "error", "code": "not-logged-in", "message": "log in first"}
        )
        await websocket.close(code=CloseCode.NOT_LOGGED_IN)
        return
    queue: asyncio.Queue[dict[str, Any]] = asyncio.Queue()
    watched: Any = NOT_YET  # so that a participant who is not live is shown at once too
    # the page sends nothing: reading is how a closed tab (or the server shutting down) is
    # noticed while no message goes out, as when the participant is not live
    closed = asyncio.create_task(closing(websocket))
    try:
        while not closed.done():
            live = services.sessions.sessions.get(participant_id)
            if live is not watched:
                if watched not in (None, NOT_YET):
                    watched.channel.watchers.discard(queue)
                watched = live
                if live is not None:
                    live.channel.watchers.add(queue)
                    if live.run is not None:
                        await websocket.send_json(live.hello())
                else:
                    with services.db.session() as db:
                        shown = not_live_message(db, participant_id)
                    await websocket.send_json(shown)
            message = asyncio.create_task(queue.get())
            done, _ = await asyncio.wait(
                {message, closed}, timeout=1.0, return_when=asyncio.FIRST_COMPLETED
            )
            if message in done:
                await websocket.send_json(message.result())
            else:
                message.cancel()
    except Exception:  # the admin closed the page while a message was going out
        pass
    finally:
        closed.cancel()
        if watched not in (None, NOT_YET):
            watched.channel.watchers.discard(queue)


async def closing(websocket: WebSocket) -> None:
    """Returns when the page closes its socket (anything else it sends is ignored)."""
    while True:
        try:
            received = await websocket.receive()
        except Exception:
            return
        if received["type"] == "websocket.disconnect":
            return


def not_live_message(db: Session, participant_id: int) -> dict[str, Any]:
    """What a watcher sees of a participant who is not live: the last step of their latest
    run, and whether they finished the study."""
    participant = db.get(Participant, participant_id)
    finished = participant is not None and participant.stage in DONE_STAGES
    text = "finished the study" if finished else "not live now"
    run = db.scalar(
        select(Run).where(Run.participant_id == participant_id).order_by(Run.id.desc()).limit(1)
    )
    last = None
    if run is not None:
        last = db.scalar(
            select(Step).where(Step.run_id == run.id).order_by(Step.index.desc()).limit(1)
        )
    if run is None or last is None:
        return {"type": "idle", "message": text, "finished": finished}
    task = make_task(RunSpec.from_dict(run.run_spec).task)
    return {
        "type": "ended",
        "message": f"{text} (last seen in {run.phase}, step {last.index})",
        "finished": finished,
        "phase": run.phase,
        "map": grid_description(task.grid, task.pit is not None),
        "cell": [last.next_x, last.next_y],
        "prev": [last.x, last.y],
        "action": last.action,
        "step": last.index,
        "goals": run.goals,
    }
