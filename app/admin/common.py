"""What the admin's routes share: looking up an experiment, redirects and downloads."""

from __future__ import annotations

from fastapi import HTTPException, Request
from fastapi.responses import RedirectResponse, Response
from sqlalchemy import select
from sqlalchemy.orm import Session

from kermitbot.study.models import Experiment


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
