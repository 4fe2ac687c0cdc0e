"""Admin pages and API. Every route here takes ``CurrentAdmin`` (login + CSRF) except the
login form itself; every state-changing action is written to the audit log."""

from __future__ import annotations

import time
from typing import Annotated
from urllib.parse import quote

from fastapi import APIRouter, Form, HTTPException, Path, Request
from fastapi.responses import HTMLResponse, JSONResponse, Response
from sqlalchemy import select

from app.admin import bonuses, data, experiments, replay, watch
from app.admin.auth import (
    COOKIE,
    CurrentAdmin,
    audit,
    end_session,
    login_allowed,
    login_succeeded,
    open_session,
    verify_login,
)
from app.admin.common import back, client_ip, database_writes
from app.routes.pages import templates
from app.services import ServicesDep, SessionDep
from kermitbot.study.models import AdminSession, AdminUser, utcnow

session_routes = APIRouter(prefix="/admin")
SessionName = Annotated[str, Path(pattern="^[0-9a-f]{64}$")]
"""Logging in and out; the open sessions."""


# --- login -----------------------------------------------------------------------------------
@session_routes.get("/login", response_class=HTMLResponse)
def login_form(request: Request, error: str = "") -> HTMLResponse:
    return templates.TemplateResponse(request, "admin/login.html", {"error": error})


@session_routes.post("/login")
def login(
    request: Request,
    db: SessionDep,
    services: ServicesDep,
    username: Annotated[str, Form()] = "",
    password: Annotated[str, Form()] = "",
) -> Response:
    username = username[:64]  # no account has a longer name; the audit log keeps no more
    settings = services.settings
    ip = client_ip(request)
    allowed = login_allowed(db, ip, username, settings.login_attempts, settings.login_window_s)
    db.commit()  # counted before the password is checked: parallel guesses count too
    if not allowed:
        services.metrics.refused("login-throttled")
        audit(db, None, "login-throttled", ip=ip, username=username)
        db.commit()
        return templates.TemplateResponse(
            request,
            "admin/login.html",
            {"error": "Too many attempts. Wait a few minutes."},
            status_code=429,
        )
    user = verify_login(db, username, password)
    if user is None:
        audit(db, None, "login-failed", ip=ip, username=username)
        db.commit()
        return templates.TemplateResponse(
            request, "admin/login.html", {"error": "Wrong name or password."}, status_code=401
        )
    login_succeeded(db, ip, username)
    user.last_login_at = utcnow()
    agent = request.headers.get("user-agent")
    secret = open_session(db, user.id, settings.admin_session_hours, ip, agent)
    audit(db, None, "login", ip=ip, username=username)
    db.commit()
    response = back("/admin")
    response.set_cookie(
        COOKIE,
        secret,
        httponly=True,
        samesite="strict",
        secure=request.url.scheme == "https",
        max_age=int(settings.admin_session_hours * 3600),
    )
    return response


@session_routes.post("/logout")
def logout(request: Request, admin: CurrentAdmin, db: SessionDep) -> Response:
    end_session(db, admin.session_id)  # the cookie is worthless from now on, wherever it is
    audit(db, admin, "logout", ip=client_ip(request))
    db.commit()
    response = back("/admin/login")
    response.delete_cookie(COOKIE)
    return response


@session_routes.get("/sessions", response_class=HTMLResponse)
def sessions_page(request: Request, admin: CurrentAdmin, db: SessionDep) -> HTMLResponse:
    """Every admin session still open, newest first, each revocable."""
    now = time.time()
    rows = db.execute(
        select(AdminSession, AdminUser.username)
        .join(AdminUser, AdminUser.id == AdminSession.admin_id)
        .where(AdminSession.ended_at.is_(None), AdminSession.expires_at > now)
        .order_by(AdminSession.created_at.desc())
    ).all()
    return templates.TemplateResponse(
        request,
        "admin/sessions.html",
        {"admin": admin, "sessions": [(row[0], row[1]) for row in rows], "now": now},
    )


@session_routes.post("/sessions/{session_id}/revoke")
def revoke_session(
    request: Request, session_id: SessionName, admin: CurrentAdmin, db: SessionDep
) -> Response:
    if db.get(AdminSession, session_id) is None:
        raise HTTPException(status_code=404, detail="no such session")
    end_session(db, session_id)
    audit(db, admin, "session-revoked", ip=client_ip(request), session=session_id[:12])
    db.commit()
    return back("/admin/login" if session_id == admin.session_id else "/admin/sessions")


def not_logged_in(request: Request) -> Response:
    if request.url.path.startswith("/admin/api/") or "text/html" not in request.headers.get(
        "accept", ""
    ):
        return JSONResponse({"detail": "log in as an admin first"}, status_code=401)
    return back(f"/admin/login?next={quote(request.url.path)}")


templates.env.globals["database_writes"] = database_writes  # every admin page says it

router = APIRouter()
for part in (
    session_routes,
    experiments.router,
    bonuses.router,
    data.router,
    replay.router,
    watch.router,
):
    router.include_router(part)
