"""The participant's websocket: ``/ws/{token}``. An explicit state machine:
connect (find or rebuild the live session) → receive (validate, dispatch; errors are
replied to and recorded, never fatal) → disconnect (pause; always cleaned up)."""

from __future__ import annotations

import logging

from fastapi import APIRouter, WebSocket, WebSocketDisconnect
from sqlalchemy import select
from sqlalchemy.exc import DBAPIError

from app.leases import LeaseHeldError
from app.live.protocol import (
    OLD_PAGE,
    CloseCode,
    ProtocolError,
    parse_client_message,
    saving_message,
    server_error_message,
    server_message,
)
from app.live.write_health import database_away, reason_of
from app.origins import origin_allowed
from app.services import Services, Token
from kermitbot.study.models import Participant

log = logging.getLogger(__name__)
router = APIRouter()


@router.websocket("/ws/{token}")
async def participant_socket(websocket: WebSocket, token: Token) -> None:
    services: Services = websocket.app.state.services
    refused = services.metrics.refused
    if not origin_allowed(websocket, services.settings):
        log.warning("websocket refused: origin %s", websocket.headers.get("origin"))
        refused("forbidden-origin")
        await websocket.close(code=CloseCode.FORBIDDEN_ORIGIN)
        return
    try:
        with services.db.session() as db:
            participant = db.scalar(select(Participant).where(Participant.token == token))
    except DBAPIError as error:
        if not database_away(error):
            raise
        await try_again_later(websocket, services, error)
        return
    await websocket.accept()
    if participant is None:
        refused("unknown-participant")
        await websocket.send_json(
            server_message("error", code="unknown-participant", message="unknown link")
        )
        await websocket.close(code=CloseCode.UNKNOWN_PARTICIPANT)
        return
    try:
        session = await services.sessions.session_for(participant.id, token)
    except DBAPIError as error:
        if not database_away(error):
            raise
        await websocket.send_json(saving_message())
        await try_again_later(websocket, services, error)
        return
    except LeaseHeldError as held:
        # Another server process drives this session (or did until it died, and its lease
        # has yet to lapse): the page reconnects by itself and lands on one that may take it.
        refused("elsewhere")
        await websocket.send_json(
            server_message(
                "error",
                code="elsewhere",
                message="this session is on another server; reconnecting",
                retry_after_s=round(held.expires_in, 1),
            )
        )
        await websocket.close(code=CloseCode.ELSEWHERE)
        return
    if session is None:
        await websocket.send_json(server_message("redirect", url=f"/p/{token}"))
        await websocket.close(code=CloseCode.NOT_LIVE)
        return
    await session.attach(websocket)
    limit = services.settings.max_message_bytes
    bucket = session.inbound  # the participant's, whichever connection: reconnecting
    try:
        while True:
            frame = await websocket.receive()
            if frame["type"] == "websocket.disconnect":
                break
            raw: str | bytes = frame.get("text") or frame.get("bytes") or b""
            if not bucket.take():
                if bucket.should_report():
                    dropped = f"too many messages: {bucket.dropped} dropped"
                    await session.reject("rate-limited", dropped)
                continue
            try:
                await session.handle(parse_client_message(raw, limit))
            except ProtocolError as error:
                text = raw if isinstance(raw, str) else raw[:300].decode(errors="replace")
                await session.reject(error.code, error.message, text)
                if error.code == OLD_PAGE:  # any page follows a redirect: to its own, reloaded
                    await session.channel.send(server_message("redirect", url=f"/p/{token}"))
            except DBAPIError as error:
                if not database_away(error):  # this message's own fault or the server's
                    log.exception("message of participant %s failed", participant.id)
                    await session.channel.send(server_error_message())
                    continue
                # the page sends it again; the outage is logged once, by the write health
                log.debug("message of %s not stored: %s", participant.id, reason_of(error))
                await session.channel.send(saving_message())
            except Exception:  # not the message's fault: say so, keep the socket and the run
                log.exception("message of participant %s failed", participant.id)
                await session.channel.send(server_error_message())
    except WebSocketDisconnect:
        pass
    except Exception:
        log.exception("websocket of participant %s failed", participant.id)
    finally:
        await session.detach(websocket)


async def try_again_later(websocket: WebSocket, services: Services, error: DBAPIError) -> None:
    """The session cannot be looked up or opened now: the page tries again by itself."""
    log.warning("websocket closed, to be tried again: the database is away (%s)", reason_of(error))
    services.metrics.refused("database-away")
    await websocket.close(code=CloseCode.TRY_AGAIN)
