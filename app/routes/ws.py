"""The participant's websocket: ``/ws/{token}``. An explicit state machine:
connect (find or rebuild the live session) → receive (validate, dispatch; errors are
replied to and recorded, never fatal) → disconnect (pause; always cleaned up)."""

from __future__ import annotations

import logging

from fastapi import APIRouter, WebSocket, WebSocketDisconnect
from sqlalchemy import select

from app.db.models import Participant
from app.protocol import ProtocolError, parse_client_message, server_message
from app.services import Services

log = logging.getLogger(__name__)
router = APIRouter()


@router.websocket("/ws/{token}")
async def participant_socket(websocket: WebSocket, token: str) -> None:
    services: Services = websocket.app.state.services
    with services.db.session() as db:
        participant = db.scalar(select(Participant).where(Participant.token == token))
    await websocket.accept()
    if participant is None:
        await websocket.send_json(
            server_message("error", code="unknown-participant", message="unknown link")
        )
        await websocket.close(code=4404)
        return
    session = await services.sessions.session_for(participant.id, token)
    if session is None:
        await websocket.send_json(server_message("redirect", url=f"/p/{token}"))
        await websocket.close(code=4100)
        return
    await session.attach(websocket)
    limit = services.settings.max_message_bytes
    try:
        while True:
            frame = await websocket.receive()
            if frame["type"] == "websocket.disconnect":
                break
            raw: str | bytes = frame.get("text") or frame.get("bytes") or b""
            try:
                await session.handle(parse_client_message(raw, limit))
            except ProtocolError as error:
                text = raw if isinstance(raw, str) else raw[:300].decode(errors="replace")
                await session.reject(error.code, error.message, text)
    except WebSocketDisconnect:
        pass
    except Exception:
        log.exception("websocket of participant %s failed", participant.id)
    finally:
        await session.detach(websocket)
