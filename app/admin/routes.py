"""Admin pages and API. Every route here takes ``CurrentAdmin`` (login + CSRF) except the
login form itself; every state-changing action is written to the audit log."""

from __future__ import annotations

import asyncio
import io
import json
import tempfile
import time
import zipfile
from pathlib import Path
from typing import Annotated, Any
from urllib.parse import quote

from fastapi import APIRouter, Form, HTTPException, Query, Request, WebSocket
from fastapi.responses import HTMLResponse, JSONResponse, RedirectResponse, Response
from sqlalchemy import delete, select
from sqlalchemy.orm import Session

from agent.config import LearnerConfig
from agent.engine import RunSpec, StopRule
from agent.gridworld import TaskSpec
from agent.planners.uct import UcbConstant
from agent.presets import PRESETS, ConditionSpec
from app import leases
from app.admin.auth import (
    COOKIE,
    CurrentAdmin,
    LoginLimiter,
    audit,
    check_password,
    make_cookie,
    read_cookie,
)
from app.admin.jobs import ReportJobs
from app.admin.monitor import monitor
from app.db.models import (
    AdminUser,
    AuditEntry,
    Base,
    Experiment,
    Participant,
    Run,
    utcnow,
)
from app.experiments import create_experiment, create_from_preset
from app.flow import hash_key, worker_hash
from app.routes.pages import templates
from app.services import RowId, Services, ServicesDep, SessionDep, Slug

router = APIRouter(prefix="/admin")
TABLES = Base.metadata.tables
STATUSES = ("open", "paused", "closed")
CUSTOM_ROWS = 6
PROLIFIC_PLACEHOLDERS = (
    "PROLIFIC_PID={{%PROLIFIC_PID%}}&STUDY_ID={{%STUDY_ID%}}&SESSION_ID={{%SESSION_ID%}}"
)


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


# --- login -----------------------------------------------------------------------------------
@router.get("/login", response_class=HTMLResponse)
def login_form(request: Request, error: str = "") -> HTMLResponse:
    return templates.TemplateResponse(request, "admin/login.html", {"error": error})


@router.post("/login")
def login(
    request: Request,
    db: SessionDep,
    services: ServicesDep,
    username: Annotated[str, Form()] = "",
    password: Annotated[str, Form()] = "",
) -> Response:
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


@router.post("/logout")
def logout(request: Request, admin: CurrentAdmin, db: SessionDep) -> Response:
    audit(db, admin, "logout", ip=client_ip(request))
    db.commit()
    response = back("/admin/login")
    response.delete_cookie(COOKIE)
    return response


# --- experiments -------------------------------------------------------------------------------
@router.get("", response_class=HTMLResponse)
def index(request: Request, admin: CurrentAdmin, db: SessionDep) -> HTMLResponse:
    experiments = db.scalars(select(Experiment).order_by(Experiment.id.desc())).all()
    return templates.TemplateResponse(
        request,
        "admin/index.html",
        {
            "admin": admin,
            "experiments": experiments,
            "presets": PRESETS,
            "rows": range(CUSTOM_ROWS),
            "learner": LearnerConfig(),
            "stop": StopRule(),
        },
    )


def check_slug(db: Session, slug: str) -> str:
    slug = slug.strip().lower()
    if not slug or not all(ch.isalnum() or ch in "-_" for ch in slug) or len(slug) > 64:
        raise HTTPException(status_code=400, detail="slug: letters, digits, - and _ only (≤ 64)")
    if db.scalar(select(Experiment).where(Experiment.slug == slug)):
        raise HTTPException(status_code=400, detail=f"an experiment {slug!r} exists already")
    return slug


@router.post("/experiments")
def create_preset_experiment(
    request: Request,
    admin: CurrentAdmin,
    db: SessionDep,
    preset: Annotated[str, Form()],
    slug: Annotated[str, Form()],
    name: Annotated[str, Form()] = "",
    study: Annotated[str, Form()] = "",
    target: Annotated[int, Form(ge=1, le=10_000)] = 25,
    completion_code: Annotated[str, Form()] = "",
    completion_url: Annotated[str, Form()] = "",
) -> Response:
    if preset not in PRESETS:
        raise HTTPException(status_code=400, detail=f"unknown preset {preset!r}")
    slug = check_slug(db, slug)
    experiment = create_from_preset(
        db,
        preset,
        slug,
        name=name or PRESETS[preset].title,
        study=study or None,
        target_per_condition=target,
        completion_code=completion_code or None,
        completion_url=completion_url or None,
    )
    audit(
        db, admin, "experiment-created", experiment.id, client_ip(request), preset=preset, slug=slug
    )
    db.commit()
    return back(f"/admin/experiments/{slug}")


def ucb_value(text: str) -> UcbConstant:
    text = text.strip()
    if text == "paper":
        return "paper"
    if text == "code":
        return "code"
    return float(text)


def custom_condition(form: Any, i: int) -> tuple[ConditionSpec, int] | None:
    name = str(form.get(f"name_{i}", "")).strip()
    if not name:
        return None
    try:
        max_goals = str(form.get(f"max_goals_{i}", "")).strip()
        default, stop = LearnerConfig(), StopRule()
        learner = LearnerConfig(
            algorithm=str(form.get(f"algorithm_{i}", default.algorithm)),  # type: ignore[arg-type]
            gamma=float(form.get(f"gamma_{i}", default.gamma)),
            vi_sweeps_per_step=int(form.get(f"sweeps_{i}", default.vi_sweeps_per_step)),
            avi_trajectories_per_step=int(
                form.get(f"trajectories_{i}", default.avi_trajectories_per_step)
            ),
            ucb_constant=ucb_value(str(form.get(f"ucb_{i}", default.ucb_constant))),
        )
        pit = form.get(f"pit_{i}") == "on"
        spec = RunSpec(
            TaskSpec(map_name="loop_maze", episodic=form.get(f"episodic_{i}") == "on", pit=pit),
            learner,
            StopRule(
                int(form.get(f"max_steps_{i}", stop.max_steps)),
                int(max_goals) if max_goals else None,
            ),
        )
        target = int(form.get(f"target_{i}", 25))
    except (TypeError, ValueError) as error:
        raise HTTPException(status_code=400, detail=f"condition {name!r}: {error}") from error
    return ConditionSpec(name, spec, "pit" if pit else "standard"), target


@router.post("/experiments/custom")
async def create_custom_experiment(
    request: Request, admin: CurrentAdmin, db: SessionDep
) -> Response:
    form = await request.form()
    slug = check_slug(db, str(form.get("slug", "")))
    rows = [c for i in range(CUSTOM_ROWS) if (c := custom_condition(form, i)) is not None]
    if not rows:
        raise HTTPException(status_code=400, detail="give at least one condition a name")
    try:
        experiment = create_experiment(
            db,
            slug,
            [c for c, _ in rows],
            name=str(form.get("name", "")) or slug,
            study=str(form.get("study", "")) or None,
            completion_code=str(form.get("completion_code", "")) or None,
            completion_url=str(form.get("completion_url", "")) or None,
        )
    except ValueError as error:
        raise HTTPException(status_code=400, detail=str(error)) from error
    for condition, (_, target) in zip(experiment.conditions, rows, strict=True):
        condition.target_participants = target
    audit(
        db, admin, "experiment-created", experiment.id, client_ip(request), custom=True, slug=slug
    )
    db.commit()
    return back(f"/admin/experiments/{slug}")


def recruitment_links(base: str, slug: str) -> dict[str, str]:
    study = f"{base}/study/{quote(slug)}"
    return {
        "prolific": f"{study}?{PROLIFIC_PLACEHOLDERS}",
        "mturk": study,
        "direct": study,
    }


@router.get("/experiments/{slug}", response_class=HTMLResponse)
def experiment_page(
    request: Request, slug: Slug, admin: CurrentAdmin, db: SessionDep, services: ServicesDep
) -> HTMLResponse:
    experiment = experiment_or_404(db, slug)
    return templates.TemplateResponse(
        request,
        "admin/experiment.html",
        {
            "admin": admin,
            "experiment": experiment,
            "links": recruitment_links(services.settings.base_url, slug),
            "monitor": monitor(db, services.sessions, experiment),
            "statuses": STATUSES,
            "exclusions": exclusion_counts(services, slug),
        },
    )


def exclusion_counts(services: Services, slug: str) -> dict[str, dict[str, int]]:
    """Exclusions by reason and condition, exactly as the analysis makes them."""
    from analysis.data import load_from_db
    from analysis.metrics import participant_metrics, window_for

    tables = load_from_db(services.settings.database_url, slug)
    window = window_for(tables.experiment.get("preset"), tables["conditions"])
    counts: dict[str, dict[str, int]] = {}
    for m in participant_metrics(tables, window, include_simulated=False):
        if m.excluded and m.excluded != "incomplete":
            reasons = counts.setdefault(m.condition or "(before training)", {})
            reasons[m.excluded] = reasons.get(m.excluded, 0) + 1
    return counts


@router.get("/api/experiments/{slug}/monitor")
def monitor_api(
    slug: Slug, admin: CurrentAdmin, db: SessionDep, services: ServicesDep
) -> dict[str, Any]:
    return monitor(db, services.sessions, experiment_or_404(db, slug))


@router.post("/experiments/{slug}/status")
def set_status(
    request: Request,
    slug: Slug,
    admin: CurrentAdmin,
    db: SessionDep,
    status: Annotated[str, Form()],
) -> Response:
    if status not in STATUSES:
        raise HTTPException(status_code=400, detail=f"status must be one of {STATUSES}")
    experiment = experiment_or_404(db, slug)
    audit(
        db,
        admin,
        "status-changed",
        experiment.id,
        client_ip(request),
        before=experiment.status,
        after=status,
    )
    experiment.status = status
    db.commit()
    return back(f"/admin/experiments/{slug}")


@router.post("/experiments/{slug}/settings")
async def update_settings(
    request: Request, slug: Slug, admin: CurrentAdmin, db: SessionDep
) -> Response:
    experiment = experiment_or_404(db, slug)
    form = await request.form()
    changes: dict[str, Any] = {}
    code = str(form.get("completion_code", experiment.completion_code)).strip()
    if not code:
        raise HTTPException(status_code=400, detail="the completion code cannot be empty")
    if code != experiment.completion_code:
        changes["completion_code"] = [experiment.completion_code, code]
        experiment.completion_code = code
    url = str(form.get("completion_url", "")).strip() or None
    if url != experiment.completion_url:
        changes["completion_url"] = [experiment.completion_url, url]
        experiment.completion_url = url
    for condition in experiment.conditions:
        value = form.get(f"target_{condition.id}")
        if value is not None and str(value).strip():
            try:
                target = int(str(value))
            except ValueError as error:
                raise HTTPException(
                    status_code=400, detail=f"target of {condition.name}: {error}"
                ) from error
            if target < 0:
                raise HTTPException(status_code=400, detail="targets must be ≥ 0")
            if target != condition.target_participants:
                changes[f"target {condition.name}"] = [condition.target_participants, target]
                condition.target_participants = target
    audit(db, admin, "settings-changed", experiment.id, client_ip(request), **changes)
    db.commit()
    return back(f"/admin/experiments/{slug}")


# --- data ------------------------------------------------------------------------------------
@router.get("/experiments/{slug}/export.zip")
def export_csv(
    request: Request, slug: Slug, admin: CurrentAdmin, db: SessionDep, services: ServicesDep
) -> Response:
    from analysis.data import load_from_db, write_export

    experiment = experiment_or_404(db, slug)
    tables = load_from_db(services.settings.database_url, slug)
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
    from analysis.data import load_from_db, to_text

    experiment = experiment_or_404(db, slug)
    tables = load_from_db(services.settings.database_url, slug)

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
        services.settings.database_url,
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
    for run_table in (TABLES["credits"], TABLES["feedback"], TABLES["steps"]):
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
    return templates.TemplateResponse(
        request,
        "admin/participants.html",
        {
            "admin": admin,
            "experiment": experiment,
            "participants": participants,
            "conditions": conditions,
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
@router.get("/watch/{participant_id}", response_class=HTMLResponse)
def watch_page(
    request: Request, participant_id: RowId, admin: CurrentAdmin, db: SessionDep
) -> HTMLResponse:
    participant = db.get(Participant, participant_id)
    if participant is None:
        raise HTTPException(status_code=404, detail="no such participant")
    return templates.TemplateResponse(
        request, "admin/watch.html", {"admin": admin, "participant": participant}
    )


@router.websocket("/ws/watch/{participant_id}")
async def watch_socket(websocket: WebSocket, participant_id: RowId) -> None:
    """Read-only: the participant's grid, moves and key presses as they happen."""
    services: Services = websocket.app.state.services
    data = read_cookie(services, websocket.cookies.get(COOKIE, ""))
    with services.db.session() as db:
        admin = db.get(AdminUser, data.get("admin")) if data else None
    await websocket.accept()
    if admin is None:
        await websocket.send_json(
            {"type": "error", "code": "not-logged-in", "message": "log in first"}
        )
        await websocket.close(code=4401)
        return
    queue: asyncio.Queue[dict[str, Any]] = asyncio.Queue()
    watched = None
    try:
        while True:
            live = services.sessions.sessions.get(participant_id)
            if live is not watched:
                if watched is not None:
                    watched.channel.watchers.discard(queue)
                watched = live
                if live is not None:
                    live.channel.watchers.add(queue)
                    if live.run is not None:
                        await websocket.send_json(live.hello())
                else:
                    await websocket.send_json({"type": "idle", "message": "no live session now"})
            try:
                message = await asyncio.wait_for(queue.get(), timeout=1.0)
            except TimeoutError:
                continue
            await websocket.send_json(message)
    except Exception:  # the admin closed the page
        pass
    finally:
        if watched is not None:
            watched.channel.watchers.discard(queue)


def not_logged_in(request: Request) -> Response:
    if request.url.path.startswith("/admin/api/") or "text/html" not in request.headers.get(
        "accept", ""
    ):
        return JSONResponse({"detail": "log in as an admin first"}, status_code=401)
    return back(f"/admin/login?next={quote(request.url.path)}")
