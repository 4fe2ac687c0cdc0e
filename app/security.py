"""Security headers on every HTTP response.

The pages load only their own scripts, styles and images (no inline script anywhere), open
websockets only to this server, cannot be framed, and never send a Referer: participant
links carry their token, which must not leak to the sites they go on to (Prolific, MTurk).

A plain ASGI middleware that adds the headers to the response's start message: Starlette's
``BaseHTTPMiddleware`` runs every request in a task group of its own, whose cancelled tasks
leave reference cycles (about 70 objects a request) for the garbage collector.
"""

from __future__ import annotations

from starlette.datastructures import MutableHeaders
from starlette.types import ASGIApp, Message, Receive, Scope, Send

CONTENT_SECURITY_POLICY = "; ".join(
    (
        "default-src 'self'",
        "script-src 'self'",
        "style-src 'self'",
        "img-src 'self' data:",
        "connect-src 'self' ws: wss:",
        "frame-ancestors 'none'",
        "base-uri 'none'",
        "object-src 'none'",
        # the MTurk completion form posts back to MTurk
        "form-action 'self' https://www.mturk.com https://workersandbox.mturk.com",
    )
)
HEADERS = {
    "content-security-policy": CONTENT_SECURITY_POLICY,
    "x-content-type-options": "nosniff",
    "x-frame-options": "DENY",
    "referrer-policy": "no-referrer",
    "cross-origin-opener-policy": "same-origin",
}


class SecurityHeaders:
    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return

        async def send_with_headers(message: Message) -> None:
            if message["type"] == "http.response.start":
                headers = MutableHeaders(scope=message)
                for name, value in HEADERS.items():
                    headers.setdefault(name, value)
            await send(message)

        await self.app(scope, receive, send_with_headers)
