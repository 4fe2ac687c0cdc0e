"""Admin accounts from the command line: ``kermitbot admin create-user`` and
``kermitbot admin set-password``, for when no admin can log in (a lost password:
``KERMITBOT_ADMIN_PASSWORD`` only applies when the first account is created)."""

from __future__ import annotations

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.admin.auth import hash_password
from kermitbot.study.models import AdminSession, AdminUser, AuditEntry, utcnow

MIN_PASSWORD_LENGTH = 10
MAX_USERNAME_LENGTH = 64


class AccountError(ValueError):
    pass


def check_new_password(password: str) -> None:
    if len(password) < MIN_PASSWORD_LENGTH:
        raise AccountError(f"the password needs at least {MIN_PASSWORD_LENGTH} characters")


def create_user(session: Session, username: str, password: str) -> None:
    if not username or len(username) > MAX_USERNAME_LENGTH or username != username.strip():
        raise AccountError(
            f"a username has 1 to {MAX_USERNAME_LENGTH} characters, no spaces around"
        )
    if session.scalar(select(AdminUser).where(AdminUser.username == username)):
        raise AccountError(f"admin {username!r} exists; use set-password to change its password")
    check_new_password(password)
    session.add(AdminUser(username=username, password_hash=hash_password(password)))
    session.add(AuditEntry(action="admin-created", detail={"username": username, "by": "cli"}))


def set_password(session: Session, username: str, password: str) -> int:
    """A new password for ``username``; every session it had open ends (whoever held the old
    password is logged out). Returns how many sessions ended."""
    user = session.scalar(select(AdminUser).where(AdminUser.username == username))
    if user is None:
        known = session.scalars(select(AdminUser.username).order_by(AdminUser.username)).all()
        raise AccountError(f"no admin {username!r}; admins: {', '.join(known) or 'none'}")
    check_new_password(password)
    user.password_hash = hash_password(password)
    open_sessions = session.scalars(
        select(AdminSession).where(
            AdminSession.admin_id == user.id, AdminSession.ended_at.is_(None)
        )
    ).all()
    for open_session in open_sessions:
        open_session.ended_at = utcnow()
    ended = len(open_sessions)
    session.add(
        AuditEntry(
            admin_id=user.id,
            action="admin-password-set",
            detail={"username": username, "by": "cli", "sessions_ended": ended},
        )
    )
    return ended
