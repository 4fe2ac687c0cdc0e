"""What a running server holds, and the dependencies routes use to reach it."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from typing import Annotated

from fastapi import Depends, Path, Request
from sqlalchemy.orm import Session

from app.live.manager import SessionManager
from app.live.recorder import Recorder
from app.metrics import ServerMetrics
from app.settings import Settings
from kermitbot.study.database import Database


@dataclass
class Services:
    settings: Settings
    db: Database
    recorder: Recorder
    sessions: SessionManager
    metrics: ServerMetrics


def get_services(request: Request) -> Services:
    services: Services = request.app.state.services
    return services


def get_db_session(services: Annotated[Services, Depends(get_services)]) -> Iterator[Session]:
    """A session per request; handlers that change data commit before they answer, so the
    next request (often the redirect's target) sees the change."""
    with services.db.session() as session:
        yield session


ServicesDep = Annotated[Services, Depends(get_services)]
SessionDep = Annotated[Session, Depends(get_db_session)]


# Path parameters, checked before any handler sees them: a malformed value is a wrong URL
# (404), never a database error (NUL bytes, integers beyond a column's range).
Token = Annotated[str, Path(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_-]+$")]
Slug = Annotated[str, Path(min_length=1, max_length=64, pattern=r"^[\w-]+$")]
RowId = Annotated[int, Path(ge=1, le=2**31 - 1)]
