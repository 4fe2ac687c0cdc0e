"""Secrets the server makes for itself once, at first start, and keeps in the database (so
every server process sharing it agrees): the worker-id hash key and the admin-session key.
A configured ``KERMITBOT_SECRET_KEY`` takes their place."""

from __future__ import annotations

import secrets

from sqlalchemy.orm import Session

from kermitbot.study.models import ServerKey

SERVER_KEYS = ("worker_hash", "admin_session")


def ensure_server_keys(session: Session) -> None:
    for name in SERVER_KEYS:
        if session.get(ServerKey, name) is None:
            session.add(ServerKey(name=name, value=secrets.token_hex(32)))


def server_key(session: Session, name: str, configured: str) -> str:
    if configured:
        return configured
    key = session.get(ServerKey, name)
    if key is None:
        raise RuntimeError("server keys missing: prepare_database() was not run")
    return key.value
