"""Admin accounts: argon2 passwords, sessions held in the database (an HTTP-only cookie holds
only a random secret), CSRF tokens, login attempts counted in the database, and the
``CurrentAdmin`` dependency every admin route takes."""

from __future__ import annotations

import hashlib
import hmac
import secrets
import time
from dataclasses import dataclass
from typing import Annotated, Any

from argon2 import PasswordHasher
from argon2.exceptions import InvalidHashError, VerificationError
from fastapi import Depends, HTTPException, Request
from sqlalchemy import delete, func, select
from sqlalchemy.exc import OperationalError
from sqlalchemy.orm import Session

from app.attempt_limits import allow, throttle_key
from app.services import SessionDep
from kermitbot.study.models import AdminSession, AdminUser, AuditEntry, Throttle, utcnow

COOKIE = "kb_admin"
CSRF_HEADER = "x-csrf-token"
SEEN_EVERY_S = 60.0
"""How often a session's ``last_seen_at`` is brought up to date."""
hasher = PasswordHasher()


class NotLoggedInError(Exception):
    """Raised by the admin dependency; pages redirect to the login form, APIs answer 401."""


def hash_password(password: str) -> str:
    return hasher.hash(password)


def check_password(stored: str, password: str) -> bool:
    try:
        return hasher.verify(stored, password)
    except (VerificationError, InvalidHashError):
        return False


def ensure_first_admin(session: Session, username: str, password: str) -> str | None:
    """Create the first account if there is none; returns a generated one-time password."""
    if session.scalar(select(func.count()).select_from(AdminUser)):
        return None
    generated = None if password else secrets.token_urlsafe(12)
    session.add(
        AdminUser(username=username, password_hash=hash_password(password or str(generated)))
    )
    session.add(AuditEntry(action="admin-created", detail={"username": username}))
    return generated


@dataclass(frozen=True)
class Admin:
    id: int
    username: str
    csrf: str
    session_id: str


def session_id_of(secret: str) -> str:
    """The stored name of a session: the cookie's secret itself is never stored."""
    return hashlib.sha256(secret.encode()).hexdigest()


def open_session(
    db: Session, admin_id: int, hours: float, ip: str | None, user_agent: str | None
) -> str:
    """A new session for ``admin_id`` in the transaction; returns the cookie's secret."""
    secret = secrets.token_urlsafe(32)
    now = time.time()
    db.add(
        AdminSession(
            id=session_id_of(secret),
            admin_id=admin_id,
            csrf=secrets.token_urlsafe(24),
            expires_at=now + hours * 3600,
            last_seen_at=now,
            ip=ip,
            user_agent=user_agent,
        )
    )
    return secret


def live_session(db: Session, secret: str) -> tuple[AdminSession, AdminUser] | None:
    """The open, unexpired session a cookie names, and its admin; seen now."""
    if not secret:
        return None
    found = db.get(AdminSession, session_id_of(secret))
    now = time.time()
    if found is None or found.ended_at is not None or found.expires_at <= now:
        return None
    user = db.get(AdminUser, found.admin_id)
    if user is None:
        return None
    if now - found.last_seen_at > SEEN_EVERY_S:  # one write a minute, not one a request
        found.last_seen_at = now
        try:
            db.commit()
        except OperationalError:  # the disk is full or the database away: the pages, which
            db.rollback()  # say so, are still shown
    return found, user


def end_session(db: Session, session_id: str) -> None:
    found = db.get(AdminSession, session_id)
    if found is not None and found.ended_at is None:
        found.ended_at = utcnow()


def current_admin(request: Request, db: SessionDep) -> Admin:
    """The logged-in admin; state-changing requests must carry the session's CSRF token."""
    found = live_session(db, request.cookies.get(COOKIE, ""))
    if found is None:
        raise NotLoggedInError()
    session, user = found
    return Admin(user.id, user.username, session.csrf, session.id)


async def check_csrf(request: Request, admin: Annotated[Admin, Depends(current_admin)]) -> Admin:
    if request.method in ("GET", "HEAD", "OPTIONS"):
        return admin
    sent = request.headers.get(CSRF_HEADER)
    if sent is None and request.headers.get("content-type", "").startswith(
        ("application/x-www-form-urlencoded", "multipart/form-data")
    ):
        sent = str((await request.form()).get("csrf", ""))
    if not sent or not hmac.compare_digest(sent, admin.csrf):
        raise HTTPException(status_code=403, detail="missing or wrong CSRF token; reload the page")
    return admin


CurrentAdmin = Annotated[Admin, Depends(check_csrf)]


# A known name is checked against its hash, an unknown one against this: both cost one
# argon2 verification, so the time of an answer does not say whether the name exists.
UNKNOWN_USER_HASH = hasher.hash(secrets.token_urlsafe(16))


def login_key(ip: str, username: str) -> str:
    return throttle_key("login", ip, username)


def login_allowed(db: Session, ip: str, username: str, attempts: int, window_s: float) -> bool:
    """Count a login attempt for (address, name) in the database, before its password is
    checked: attempts running at once each count, so no more than ``attempts`` are ever
    checked in a window, and every server process counts together."""
    return allow(db, login_key(ip, username), attempts, window_s, time.time())


def login_succeeded(db: Session, ip: str, username: str) -> None:
    db.execute(delete(Throttle).where(Throttle.key == login_key(ip, username)))


def verify_login(db: Session, username: str, password: str) -> AdminUser | None:
    """The account whose name and password these are; the same work whether it exists."""
    user = db.scalar(select(AdminUser).where(AdminUser.username == username))
    matches = check_password(user.password_hash if user else UNKNOWN_USER_HASH, password)
    return user if user is not None and matches else None


def audit(
    db: Session,
    admin: Admin | None,
    action: str,
    experiment_id: int | None = None,
    ip: str | None = None,
    **detail: Any,
) -> None:
    db.add(
        AuditEntry(
            admin_id=admin.id if admin else None,
            action=action,
            experiment_id=experiment_id,
            detail=detail,
            ip=ip,
        )
    )
