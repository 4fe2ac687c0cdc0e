"""Admin accounts: argon2 passwords, signed HTTP-only session cookies, CSRF tokens, login
rate limiting, and the ``CurrentAdmin`` dependency every admin route takes."""

from __future__ import annotations

import hmac
import secrets
import time
from collections import defaultdict, deque
from dataclasses import dataclass
from typing import Annotated, Any

from argon2 import PasswordHasher
from argon2.exceptions import InvalidHashError, VerificationError
from fastapi import Depends, HTTPException, Request
from itsdangerous import BadSignature, URLSafeTimedSerializer
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from app.db.models import AdminUser, AuditEntry
from app.keys import server_key
from app.services import Services, ServicesDep, SessionDep

COOKIE = "kb_admin"
CSRF_HEADER = "x-csrf-token"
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


def serializer(services: Services) -> URLSafeTimedSerializer:
    with services.db.session() as session:
        key = server_key(session, "admin_session", services.settings.secret_key)
    return URLSafeTimedSerializer(key, salt="kermitbot-admin")


@dataclass(frozen=True)
class Admin:
    id: int
    username: str
    csrf: str


def make_cookie(services: Services, admin_id: int) -> str:
    return str(serializer(services).dumps({"admin": admin_id, "csrf": secrets.token_urlsafe(24)}))


def read_cookie(services: Services, value: str) -> dict[str, Any] | None:
    try:
        data = serializer(services).loads(
            value, max_age=int(services.settings.admin_session_hours * 3600)
        )
    except BadSignature:
        return None
    return data if isinstance(data, dict) else None


def current_admin(request: Request, services: ServicesDep, db: SessionDep) -> Admin:
    """The logged-in admin; state-changing requests must carry the session's CSRF token."""
    data = read_cookie(services, request.cookies.get(COOKIE, ""))
    user = db.get(AdminUser, data.get("admin")) if data else None
    if data is None or user is None:
        raise NotLoggedInError()
    return Admin(user.id, user.username, str(data["csrf"]))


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


class LoginLimiter:
    """Failed logins per (address, name) in a sliding window; in memory, per server process."""

    def __init__(self, attempts: int, window_s: float) -> None:
        self.attempts = attempts
        self.window_s = window_s
        self.failures: dict[tuple[str, str], deque[float]] = defaultdict(deque)

    def _recent(self, key: tuple[str, str]) -> deque[float]:
        times = self.failures[key]
        while times and times[0] < time.monotonic() - self.window_s:
            times.popleft()
        return times

    def blocked(self, ip: str, username: str) -> bool:
        return len(self._recent((ip, username))) >= self.attempts

    def failed(self, ip: str, username: str) -> None:
        self._recent((ip, username)).append(time.monotonic())

    def succeeded(self, ip: str, username: str) -> None:
        self.failures.pop((ip, username), None)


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
