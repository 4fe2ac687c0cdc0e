"""Admin pages and API. Every route here takes ``CurrentAdmin`` (login + CSRF) except the
login form itself; every state-changing action is written to the audit log."""

from __future__ import annotations

from typing import Annotated
from urllib.parse import quote

from fastapi import APIRouter, Form, Request
from fastapi.responses import HTMLResponse, JSONResponse, Response
from sqlalchemy import select

from app.admin import data, experiments, watch
from app.admin.auth import COOKIE, CurrentAdmin, LoginLimiter, audit, check_password, make_cookie
from app.admin.common import back, client_ip
from app.db.models import AdminUser, utcnow
from app.routes.pages import templates
from app.services import ServicesDep, SessionDep

session_routes = APIRouter(prefix="/admin")
"""Logging in and out."""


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
    limiter: LoginLimiter = request.app.state.login_limiter
    ip = client_ip(request)
    if limiter.blocked(ip, username):
        audit(db, None, "login-throttled", ip=ip, username=username)
        db.commit()
        return templates.TemplateResponse(
            request,
            "admin/login.html",
            {"error": "Too many attempts. Wait a few minutes."},
            status_code=429,
        )
    user = db.scalar(select(AdminUser).where(AdminUser.username == username))
    if user is None or not check_password(user.password_hash, password):
        limiter.failed(ip, username)
        audit(db, None, "login-failed", ip=ip, username=username)
        db.commit()
        return templates.TemplateResponse(
            request, "admin/login.html", {"error": "Wrong name or password."}, status_code=401
        )
    limiter.succeeded(ip, username)
    user.last_login_at = utcnow()
    audit(db, None, "login", ip=ip, username=username)
    db.commit()
    response = back("/admin")
    response.set_cookie(
        COOKIE,
        make_cookie(services, user.id),
        httponly=True,
        samesite="strict",
        secure=request.url.scheme == "https",
        max_age=int(services.settings.admin_session_hours * 3600),
    )
    return response


@session_routes.post("/logout")
def logout(request: Request, admin: CurrentAdmin, db: SessionDep) -> Response:
    audit(db, admin, "logout", ip=client_ip(request))
    db.commit()
    response = back("/admin/login")
    response.delete_cookie(COOKIE)
    return response


def not_logged_in(request: Request) -> Response:
    if request.url.path.startswith("/admin/api/") or "text/html" not in request.headers.get(
        "accept", ""
    ):
        return JSONResponse({"detail": "log in as an admin first"}, status_code=401)
    return back(f"/admin/login?next={quote(request.url.path)}")


router = APIRouter()
for part in (session_routes, experiments.router, data.router, watch.router):
    router.include_router(part)
