"""The participant's websocket: ``/ws/{token}``. An explicit state machine:
connect (find or rebuild the live session) → receive (validate, dispatch; errors are
replied to and recorded, never fatal) → disconnect (pause; always cleaned up)."""

from __future__ import annotations

import logging
import time

from fastapi import APIRouter, WebSocket, WebSocketDisconnect
from sqlalchemy import select

from app.db.models import Participant
from app.leases import LeaseHeldError
from app.protocol import CloseCode, ProtocolError, parse_client_message, server_message
from app.services import Services, Token

log = logging.getLogger(__name__)
router = APIRouter()


class TokenBucket:
    """Messages per second per connection, with a burst of twice the rate."""

    def __init__(self, rate: float) -> None:
        self.rate = rate
        self.capacity = 2 * rate
        self.tokens = self.capacity
        self.updated = time.monotonic()
        self.dropped = 0
        self.reported_at = 0.0

    def take(self) -> bool:
        now = time.monotonic()
        self.tokens = min(self.capacity, self.tokens + (now - self.updated) * self.rate)
        self.updated = now
        if self.tokens >= 1:
            self.tokens -= 1
            return True
        self.dropped += 1
        return False

    def should_report(self) -> bool:
        """At most one error reply (and record) per second while a flood lasts."""
        now = time.monotonic()
        if now - self.reported_at >= 1.0:
            self.reported_at = now
            return True
        return False


@router.websocket("/ws/{token}")
async def participant_socket(websocket: WebSocket, token: Token) -> None:
    services: Services = websocket.app.state.services
    with services.db.session() as db:
        participant = db.scalar(select(Participant).where(Participant.token == token))
    await websocket.accept()
    if participant is None:
        await websocket.send_json(
            server_message("error", code="unknown-participant", message="unknown link")
        )
        await websocket.close(code=CloseCode.UNKNOWN_PARTICIPANT)
        return
    try:
        session = await services.sessions.session_for(participant.id, token)
    except LeaseHeldError as held:
        # Another server process drives this session (or did until it died, and its lease
        # has yet to lapse): the page reconnects by itself and lands on one that may take it.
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
    bucket = TokenBucket(services.settings.max_messages_per_s)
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
            except Exception:  # not the message's fault: say so, keep the socket and the run
                log.exception("message of participant %s failed", participant.id)
                await session.channel.send(
                    server_message("error", code="server", message="a server error occurred")
                )
    except WebSocketDisconnect:
        pass
    except Exception:
        log.exception("websocket of participant %s failed", participant.id)
    finally:
        await session.detach(websocket)
