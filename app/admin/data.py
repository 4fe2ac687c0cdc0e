"""The experiment's data: exports, report jobs, participants (listed, deleted) and the audit log."""

from __future__ import annotations

import io
import json
import tempfile
import time
import zipfile
from pathlib import Path
from typing import Annotated, Any

from fastapi import APIRouter, HTTPException, Query, Request
from fastapi.responses import HTMLResponse, Response
from sqlalchemy import delete, select

from analysis.data import load_from_db, to_text, write_export
from app import leases
from app.admin.auth import CurrentAdmin, audit
from app.admin.common import back, client_ip, download, experiment_or_404
from app.admin.jobs import ReportJobs
from app.admin.replay import REPLAYED_PHASES
from app.flow import hash_key, worker_hash
from app.routes.pages import templates
from app.services import RowId, ServicesDep, SessionDep, Slug
from kermitbot.study.models import AdminUser, AuditEntry, Base, Experiment, Participant, Run

router = APIRouter(prefix="/admin")
TABLES = Base.metadata.tables


@router.get("/experiments/{slug}/export.zip")
def export_csv(
    request: Request, slug: Slug, admin: CurrentAdmin, db: SessionDep, services: ServicesDep
) -> Response:

    experiment = experiment_or_404(db, slug)
    tables = load_from_db(services.db.engine, slug)
    buffer = io.BytesIO()
    with (
        tempfile.TemporaryDirectory() as folder,
        zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as bundle,
    ):
        for path in write_export(tables, Path(folder)):
            bundle.write(path, f"{slug}/{path.name}")
    audit(db, admin, "exported-csv", experiment.id, client_ip(request))
    db.commit()
    return download(buffer.getvalue(), "application/zip", f"{slug}-export.zip")


@router.get("/experiments/{slug}/export.json")
def export_json(
    request: Request, slug: Slug, admin: CurrentAdmin, db: SessionDep, services: ServicesDep
) -> Response:
    experiment = experiment_or_404(db, slug)
    tables = load_from_db(services.db.engine, slug)

    def plain(value: Any) -> Any:
        return (
            value
            if isinstance(value, int | float | str | bool | dict | list) or value is None
            else to_text(value)
        )

    data = {
        name: [{k: plain(v) for k, v in row.items()} for row in rows]
        for name, rows in tables.rows.items()
    }
    audit(db, admin, "exported-json", experiment.id, client_ip(request))
    db.commit()
    return download(json.dumps(data, default=str), "application/json", f"{slug}.json")


@router.post("/experiments/{slug}/report")
def start_report(
    request: Request, slug: Slug, admin: CurrentAdmin, db: SessionDep, services: ServicesDep
) -> dict[str, Any]:
    experiment = experiment_or_404(db, slug)
    jobs: ReportJobs = request.app.state.report_jobs
    job = jobs.start(
        services.db.engine,
        slug,
        include_simulated=request.query_params.get("simulated") == "1",
    )
    audit(db, admin, "report-requested", experiment.id, client_ip(request), job=job.id)
    db.commit()
    return job.status()


@router.get("/api/jobs/{job_id}")
def job_status(request: Request, job_id: str, admin: CurrentAdmin) -> dict[str, Any]:
    jobs: ReportJobs = request.app.state.report_jobs
    job = jobs.get(job_id)
    if job is None:
        raise HTTPException(status_code=404, detail="no such report job")
    return job.status()


@router.get("/jobs/{job_id}/report.zip")
def download_report(request: Request, job_id: str, admin: CurrentAdmin) -> Response:
    jobs: ReportJobs = request.app.state.report_jobs
    job = jobs.get(job_id)
    if job is None or job.folder is None or job.state != "done":
        raise HTTPException(status_code=404, detail="the report is not ready")
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as bundle:
        for path in sorted(job.folder.rglob("*")):
            if path.is_file():
                bundle.write(path, f"report/{path.relative_to(job.folder)}")
    return download(buffer.getvalue(), "application/zip", f"{job.slug}-report.zip")


@router.post("/participants/{participant_id}/delete")
def delete_participant(
    request: Request,
    participant_id: RowId,
    admin: CurrentAdmin,
    db: SessionDep,
    services: ServicesDep,
) -> Response:
    """Erase one participant's data on request (GDPR-style); the audit log keeps the fact."""
    participant = db.get(Participant, participant_id)
    if participant is None:
        raise HTTPException(status_code=404, detail="no such participant")
    if participant_id in services.sessions.sessions or leases.live_owner(
        db, participant_id, time.time()
    ):
        raise HTTPException(
            status_code=409, detail="this participant is in a live session; try again when it ends"
        )
    experiment = db.get(Experiment, participant.experiment_id)
    runs = select(Run.id).where(Run.participant_id == participant_id)
    for run_table in (TABLES["credits"], TABLES["presses"], TABLES["steps"]):
        db.execute(delete(run_table).where(run_table.c.run_id.in_(runs)))
    for name in ("session_events", "runs", "survey_answers", "assignments", "refusals"):
        table = TABLES[name]
        db.execute(delete(table).where(table.c.participant_id == participant_id))
    leases.forget(db, participant_id)
    db.delete(participant)
    audit(
        db,
        admin,
        "participant-deleted",
        participant.experiment_id,
        client_ip(request),
        participant_id=participant_id,
    )
    db.commit()
    return back(f"/admin/experiments/{experiment.slug}" if experiment else "/admin")


@router.get("/experiments/{slug}/participants", response_class=HTMLResponse)
def participants_page(
    request: Request,
    slug: Slug,
    admin: CurrentAdmin,
    db: SessionDep,
    services: ServicesDep,
    worker: Annotated[str, Query(max_length=200)] = "",
) -> HTMLResponse:
    """Participants by worker hash (raw worker ids appear only in the export); ``worker``
    finds one by the id the platform shows, hashed here as at entry."""
    experiment = experiment_or_404(db, slug)
    query = select(Participant).where(Participant.experiment_id == experiment.id)
    if worker.strip():
        key = hash_key(db, services.settings.secret_key)
        hashes = [worker_hash(key, platform, worker.strip()) for platform in ("prolific", "mturk")]
        query = query.where(Participant.worker_hash.in_(hashes))
    participants = db.scalars(query.order_by(Participant.id)).all()
    conditions = {c.id: c.name for c in experiment.conditions}
    runs: dict[int, list[tuple[str, int]]] = {}
    for pid, phase, run_id in db.execute(
        select(Run.participant_id, Run.phase, Run.id)
        .join(Participant)
        .where(Participant.experiment_id == experiment.id, Run.phase.in_(REPLAYED_PHASES))
        .order_by(Run.id)
    ):
        runs.setdefault(pid, []).append((phase, run_id))
    return templates.TemplateResponse(
        request,
        "admin/participants.html",
        {
            "admin": admin,
            "experiment": experiment,
            "participants": participants,
            "conditions": conditions,
            "runs": runs,
            "worker": worker,
        },
    )


@router.get("/audit", response_class=HTMLResponse)
def audit_page(request: Request, admin: CurrentAdmin, db: SessionDep) -> HTMLResponse:
    entries = db.scalars(select(AuditEntry).order_by(AuditEntry.id.desc()).limit(500)).all()
    names = {u.id: u.username for u in db.scalars(select(AdminUser))}
    return templates.TemplateResponse(
        request, "admin/audit.html", {"admin": admin, "entries": entries, "names": names}
    )


# --- live view ---------------------------------------------------------------------------------
