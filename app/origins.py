"""Which pages may open the server's websockets. A browser always says where a websocket
comes from (``Origin``), and a page of another site must not drive a participant's session
or read an admin's live view with the cookies the browser holds for this one; clients that
are not browsers (bots, the load generator) send no ``Origin`` and are let in."""

from __future__ import annotations

from urllib.parse import urlsplit

from starlette.requests import HTTPConnection

from app.settings import Settings


def origin_of(url: str) -> str:
    parts = urlsplit(url)
    return f"{parts.scheme}://{parts.netloc}".lower()


def origin_allowed(connection: HTTPConnection, settings: Settings) -> bool:
    """The socket's page is of this server: the host it asked for, the public URL, or one of
    ``allowed_origins``."""
    origin = connection.headers.get("origin")
    if origin is None:
        return True
    origin = origin.lower()
    host = connection.headers.get("host", "").lower()
    allowed = {origin_of(settings.base_url), *(origin_of(o) for o in settings.allowed_origins)}
    return origin in allowed or (bool(host) and urlsplit(origin).netloc == host)
