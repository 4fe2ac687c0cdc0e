"""The application factory."""

from __future__ import annotations

import logging
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

from fastapi import FastAPI, Request
from fastapi.responses import JSONResponse, Response
from fastapi.staticfiles import StaticFiles
from sqlalchemy.exc import IntegrityError
from starlette.exceptions import HTTPException as StarletteHTTPException

from app.db.session import Database, upgrade_schema
from app.experiments import ensure_demo_study
from app.flow import ensure_server_keys
from app.live import SessionManager
from app.recorder import Recorder
from app.routes import pages, ws
from app.services import Services
from app.settings import ROOT, Settings, get_settings

log = logging.getLogger(__name__)


def prepare_database(settings: Settings) -> Database:
    """Upgrade the schema to the newest revision and, if asked, create the demo study."""
    upgrade_schema(settings.database_url)
    db = Database(settings.database_url)
    try:
        with db.transaction() as session:
            ensure_server_keys(session)
    except IntegrityError:  # another server process made them at the same moment
        pass
    if settings.demo_study:
        with db.transaction() as session:
            ensure_demo_study(session)
    return db


def create_app(settings: Settings | None = None) -> FastAPI:
    settings = settings or get_settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        db = prepare_database(settings)
        recorder = Recorder(db, settings.group_commit_ms / 1000)
        await recorder.start()
        manager = SessionManager(settings, recorder)
        app.state.services = Services(settings, db, recorder, manager)
        try:
            yield
        finally:
            await manager.shutdown()
            await recorder.stop()
            db.dispose()

    app = FastAPI(title="Kermitbot", lifespan=lifespan, docs_url=None, redoc_url=None)
    app.mount("/static", StaticFiles(directory=str(ROOT / "static")), name="static")
    app.include_router(pages.router)
    app.include_router(ws.router)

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
