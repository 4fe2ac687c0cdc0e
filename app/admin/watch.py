"""Watching a participant's session live, read-only."""

from __future__ import annotations

import asyncio
from typing import Any

from fastapi import APIRouter, HTTPException, Request, WebSocket
from fastapi.responses import HTMLResponse

from app.admin.auth import COOKIE, CurrentAdmin, live_session
from app.db.models import Participant
from app.origins import origin_allowed
from app.protocol import CloseCode
from app.routes.pages import templates
from app.services import RowId, Services, SessionDep

router = APIRouter(prefix="/admin")


@router.get("/watch/{participant_id}", response_class=HTMLResponse)
def watch_page(
    request: Request, participant_id: RowId, admin: CurrentAdmin, db: SessionDep
) -> HTMLResponse:
    participant = db.get(Participant, participant_id)
    if participant is None:
        raise HTTPException(status_code=404, detail="no such participant")
    return templates.TemplateResponse(
        request, "admin/watch.html", {"admin": admin, "participant": participant}
    )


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
        await websocket.close(code=4401)
        return
    queue: asyncio.Queue[dict[str, Any]] = asyncio.Queue()
    watched = None
    try:
        while True:
            live = services.sessions.sessions.get(participant_id)
            if live is not watched:
                if watched is not None:
                    watched.channel.watchers.discard(queue)
                watched = live
                if live is not None:
                    live.channel.watchers.add(queue)
                    if live.run is not None:
                        await websocket.send_json(live.hello())
                else:
                    await websocket.send_json({"type": "idle", "message": "no live session now"})
            try:
                message = await asyncio.wait_for(queue.get(), timeout=1.0)
            except TimeoutError:
                continue
            await websocket.send_json(message)
    except Exception:  # the admin closed the page
        pass
    finally:
        if watched is not None:
            watched.channel.watchers.discard(queue)
