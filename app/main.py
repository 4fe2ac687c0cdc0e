"""The application factory."""

from __future__ import annotations

import asyncio
import logging
import sys
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, Response
from fastapi.staticfiles import StaticFiles
from sqlalchemy.exc import DataError, IntegrityError
from starlette.exceptions import HTTPException as StarletteHTTPException

from agent.planners.kernels import warm_up
from app.admin import routes as admin_routes
from app.admin.auth import NotLoggedInError, ensure_first_admin
from app.admin.jobs import ReportJobs
from app.collector import CollectorPolicy
from app.live import socket
from app.live.manager import SessionManager
from app.live.recorder import Recorder
from app.metrics import ServerMetrics
from app.routes import metrics as metrics_routes
from app.routes import pages
from app.security import BodyLimit, SecurityHeaders
from app.server_keys import ensure_server_keys
from app.services import Services
from app.settings import Settings, get_settings
from kermitbot.study.database import Database, upgrade_schema
from kermitbot.study.experiments import ensure_demo_study
from kermitbot.study.files import ROOT

log = logging.getLogger(__name__)


def prepare_database(settings: Settings) -> Database:
    """Upgrade the schema to the newest revision, make the server's keys and first admin
    account, and, if asked, the demo study. A generated admin password is left in
    ``db.notices`` for the command to print once."""
    upgrade_schema(settings.database_url)
    db = Database(settings.database_url)
    try:
        with db.transaction() as session:
            ensure_server_keys(session)
            password = ensure_first_admin(session, settings.admin_username, settings.admin_password)
        if password:
            db.notices.append(
                f"First admin account: {settings.admin_username} / {password} "
                "(shown once; set KERMITBOT_ADMIN_PASSWORD to choose it)"
            )
    except IntegrityError:  # another server process made them at the same moment
        pass
    if settings.demo_study:
        with db.transaction() as session:
            ensure_demo_study(session)
    return db


def create_app(
    settings: Settings | None = None, *, server_process: bool = False, seat: str | None = None
) -> FastAPI:
    """The app. ``server_process`` (for a server process, not for tests that make many apps)
    installs the server's garbage-collection policy (``app.collector``: CPython's own full
    collections would stall every session's step loop under load) and its thread switch
    interval (``Settings.switch_interval_ms``). ``seat``: where a server process listens
    (``app.leases.seat_of``); it takes over its predecessor's leases there."""
    settings = settings or get_settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        await asyncio.to_thread(warm_up)
        db = prepare_database(settings)
        metrics = ServerMetrics()
        recorder = Recorder(db, settings.group_commit_ms / 1000, metrics)
        await recorder.start()
        manager = SessionManager(settings, recorder, seat, metrics)
        await manager.start()
        app.state.services = Services(settings, db, recorder, manager, metrics)
        app.state.report_jobs = ReportJobs()
        collector = CollectorPolicy(settings.gc_full_every_s) if server_process else None
        switch_interval = sys.getswitchinterval()
        if server_process:
            sys.setswitchinterval(settings.switch_interval_ms / 1000)
        if collector is not None:
            collector.install()
            manager.collector_pauses = collector.pauses
            manager.spawn(collector.run(lambda: len(manager.sessions)))
        try:
            yield
        finally:
            app.state.report_jobs.shutdown()
            await manager.shutdown()
            if collector is not None:
                collector.uninstall()
            sys.setswitchinterval(switch_interval)
            await recorder.stop()
            db.dispose()

    app = FastAPI(title="Kermitbot", lifespan=lifespan, docs_url=None, redoc_url=None)
    app.add_middleware(BodyLimit, max_bytes=settings.max_body_bytes)
    app.add_middleware(SecurityHeaders)
    app.mount("/static", StaticFiles(directory=str(ROOT / "static")), name="static")
    app.include_router(pages.router)
    app.include_router(metrics_routes.router)
    app.include_router(socket.router)
    app.include_router(admin_routes.router)

    @app.exception_handler(NotLoggedInError)
    async def login_first(request: Request, _: NotLoggedInError) -> Response:
        return admin_routes.not_logged_in(request)

    @app.exception_handler(RequestValidationError)
    async def malformed_request(request: Request, error: RequestValidationError) -> Response:
        # a malformed path parameter is a wrong URL; a malformed form or query is a bad request
        in_path = any(e.get("loc", ("",))[0] == "path" for e in error.errors())
        status = 404 if in_path else 422
        detail = (
            "no such page"
            if in_path
            else "malformed request: "
            + "; ".join(
                f"{'.'.join(str(p) for p in e.get('loc', ()))}: {e.get('msg', '')}"
                for e in error.errors()
            )
        )
        return await friendly_errors(request, StarletteHTTPException(status, detail))

    @app.exception_handler(DataError)
    async def unstorable_input(request: Request, error: DataError) -> Response:
        # e.g. a NUL character, which PostgreSQL cannot store in text, or a number out of range
        log.warning("refused input the database cannot store: %s %s", request.url.path, error.orig)
        detail = "the request held a value that cannot be stored (such as a NUL character)"
        return await friendly_errors(request, StarletteHTTPException(400, detail))

    @app.exception_handler(StarletteHTTPException)
    async def friendly_errors(request: Request, error: StarletteHTTPException) -> Response:
        if request.url.path.startswith("/api/") or "text/html" not in request.headers.get(
            "accept", ""
        ):
            return JSONResponse({"detail": error.detail}, status_code=error.status_code)
        return pages.templates.TemplateResponse(
            request,
            "message.html",
            {
                "title": "Page not found" if error.status_code == 404 else "Something went wrong",
                "body": str(error.detail).capitalize() + ".",
            },
            status_code=error.status_code,
        )

    return app


__all__ = ["create_app"]
