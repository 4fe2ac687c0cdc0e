"""What the admin's routes share: looking up an experiment, redirects and downloads."""

from __future__ import annotations

import time
from datetime import UTC, datetime

from fastapi import HTTPException, Request
from fastapi.responses import RedirectResponse, Response
from sqlalchemy import select
from sqlalchemy.orm import Session

from app.live.write_health import Outage
from kermitbot.study.models import Experiment

SHOW_OUTAGE_FOR_S = 24 * 3600.0
"""An outage that has ended stays on the admin pages this long."""


def client_ip(request: Request) -> str:
    return request.client.host if request.client else "unknown"


def experiment_or_404(db: Session, slug: str) -> Experiment:
    experiment = db.scalar(select(Experiment).where(Experiment.slug == slug))
    if experiment is None:
        raise HTTPException(status_code=404, detail=f"no experiment {slug!r}")
    return experiment


def back(url: str) -> RedirectResponse:
    return RedirectResponse(url, status_code=303)


def download(content: bytes | str, media_type: str, filename: str) -> Response:
    disposition = f'attachment; filename="{filename}"'
    return Response(content, media_type=media_type, headers={"content-disposition": disposition})


def database_writes(request: Request) -> dict[str, str | int] | None:
    """The latest outage of this process's database writes, as the admin pages show it:
    going on now, or ended within ``SHOW_OUTAGE_FOR_S``."""
    services = getattr(request.app.state, "services", None)
    if services is None:
        return None
    outages = services.recorder.health.outages
    outage: Outage | None = outages[-1] if outages else None
    if outage is None or (
        outage.ended is not None and time.time() - outage.ended > SHOW_OUTAGE_FOR_S
    ):
        return None
    shown: dict[str, str | int] = {
        "began": _utc(outage.began),
        "failures": outage.failures,
        "reason": outage.reason,
    }
    if outage.ended is not None:
        shown["ended"] = _utc(outage.ended)
        shown["seconds"] = f"{outage.ended - outage.began:.1f}"
    return shown


def _utc(unix: float) -> str:
    return datetime.fromtimestamp(unix, UTC).strftime("%Y-%m-%d %H:%M:%S UTC")
