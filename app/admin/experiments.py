"""Creating experiments (from a preset, or condition by condition); their page, status and
settings."""

from __future__ import annotations

import math
from typing import Annotated, Any
from urllib.parse import quote

from fastapi import APIRouter, Form, HTTPException, Request
from fastapi.responses import HTMLResponse, Response
from markupsafe import Markup
from sqlalchemy import select
from sqlalchemy.orm import Session

from agent.behaviours import TargetBehaviour
from agent.gridworld import load_map
from agent.presets import PRESETS, ConditionSpec
from analysis.data import load_from_db
from analysis.metrics import participant_metrics, window_for
from analysis.page_reports import unfocused_limit
from app.admin.auth import CurrentAdmin, audit
from app.admin.bonuses import bonus_context
from app.admin.common import back, client_ip, experiment_or_404
from app.admin.condition_form import COLUMNS, read_condition
from app.admin.monitor import monitor
from app.consent import FIELDS, consent_of, edited
from app.links import UnsafeLinkError, checked_link
from app.live.protocol import grid_description
from app.maps import MAX_MAP_CHARACTERS, MapRefusedError, check_behaviour, check_map
from app.routes.pages import DEVICE, consent_shown, journey, templates
from app.services import Services, ServicesDep, SessionDep, Slug
from kermitbot.study.experiments import create_experiment, create_from_preset
from kermitbot.study.i18n import LANGUAGES, language_of
from kermitbot.study.models import Experiment
from kermitbot.study.press_keys import US_LABELS, PressKeys, keys_of

router = APIRouter(prefix="/admin")
STATUSES = ("open", "paused", "closed")
CUSTOM_ROWS = 6
PROLIFIC_PLACEHOLDERS = (
    "PROLIFIC_PID={{%PROLIFIC_PID%}}&STUDY_ID={{%STUDY_ID%}}&SESSION_ID={{%SESSION_ID%}}"
)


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
            "columns": COLUMNS,
        },
    )


def check_slug(db: Session, slug: str) -> str:
    slug = slug.strip().lower()
    if not slug or not all(ch.isalnum() or ch in "-_" for ch in slug) or len(slug) > 64:
        raise HTTPException(status_code=400, detail="slug: letters, digits, - and _ only (≤ 64)")
    if db.scalar(select(Experiment).where(Experiment.slug == slug)):
        raise HTTPException(status_code=400, detail=f"an experiment {slug!r} exists already")
    return slug


def behaviour_of_form(
    text: str, description: str, chosen_map: tuple[str, str] | None
) -> TargetBehaviour | None:
    """The target behaviour from a form (None: the water), on the form's map, or a 400."""
    if not text.strip():
        return None
    try:
        grid = check_map(*chosen_map).grid if chosen_map else None
        return check_behaviour(text, description, grid)
    except MapRefusedError as error:
        raise HTTPException(status_code=400, detail="; ".join(error.problems)) from error


def map_of_form(name: str, text: str) -> tuple[str, str] | None:
    """The experimenter's map from a form (None: the preset's own), or a 400 saying every
    problem and where it is."""
    if not text.strip():
        return None
    try:
        checked = check_map(name, text)
    except MapRefusedError as error:
        raise HTTPException(
            status_code=400, detail="the map: " + "; ".join(error.problems)
        ) from error
    return checked.name, checked.text


@router.post("/api/maps/check")
def check_map_api(
    admin: CurrentAdmin,
    map_name: Annotated[str, Form(max_length=100)] = "",
    map_text: Annotated[str, Form(max_length=MAX_MAP_CHARACTERS)] = "",
    behaviour_text: Annotated[str, Form(max_length=MAX_MAP_CHARACTERS)] = "",
    behaviour_description: Annotated[str, Form(max_length=300)] = "",
) -> dict[str, Any]:
    """The map editor's preview: the map (Loop-Maze if none is given) as participants will
    see it, with the target behaviour's arrows, or every problem."""
    try:
        checked = check_map(map_name, map_text) if map_text.strip() else None
        grid = checked.grid if checked else load_map("loop_maze")
        behaviour = (
            check_behaviour(behaviour_text, behaviour_description, grid)
            if behaviour_text.strip()
            else None
        )
    except MapRefusedError as error:
        return {"ok": False, "problems": error.problems}
    return {
        "ok": True,
        "map": grid_description(grid, grid.pit is not None),
        "summary": checked.describe() if checked else ["Loop-Maze (no map given)"],
        "behaviour": behaviour.to_dict() if behaviour else None,
    }


def check_completion_url(url: str, services: Services) -> str | None:
    """A completion redirect URL as given (``None`` if blank), or a 400 saying why not."""
    if not url.strip():
        return None
    try:
        return checked_link(url, services.settings.completion_hosts)
    except UnsafeLinkError as error:
        raise HTTPException(status_code=400, detail=f"completion URL: {error}") from error


@router.post("/experiments")
def create_preset_experiment(
    request: Request,
    admin: CurrentAdmin,
    db: SessionDep,
    services: ServicesDep,
    preset: Annotated[str, Form()],
    slug: Annotated[str, Form()],
    name: Annotated[str, Form()] = "",
    study: Annotated[str, Form()] = "",
    target: Annotated[int, Form(ge=1, le=10_000)] = 25,
    completion_code: Annotated[str, Form()] = "",
    completion_url: Annotated[str, Form()] = "",
    map_name: Annotated[str, Form(max_length=100)] = "",
    map_text: Annotated[str, Form(max_length=MAX_MAP_CHARACTERS)] = "",
    behaviour_text: Annotated[str, Form(max_length=MAX_MAP_CHARACTERS)] = "",
    behaviour_description: Annotated[str, Form(max_length=300)] = "",
) -> Response:
    if preset not in PRESETS:
        raise HTTPException(status_code=400, detail=f"unknown preset {preset!r}")
    slug = check_slug(db, slug)
    chosen = map_of_form(map_name, map_text)
    try:
        experiment = create_from_preset(
            db,
            preset,
            slug,
            map_text=chosen,
            behaviour=behaviour_of_form(behaviour_text, behaviour_description, chosen),
            name=name or PRESETS[preset].title,
            study=study or None,
            target_per_condition=target,
            completion_code=completion_code or None,
            completion_url=check_completion_url(completion_url, services),
        )
    except ValueError as error:  # e.g. the preset has the pit and the map none
        raise HTTPException(status_code=400, detail=f"the map: {error}") from error
    audit(
        db,
        admin,
        "experiment-created",
        experiment.id,
        client_ip(request),
        preset=preset,
        slug=slug,
        map=experiment.conditions[0].run_spec["task"]["map_name"],
    )
    db.commit()
    return back(f"/admin/experiments/{slug}")


@router.post("/experiments/custom")
async def create_custom_experiment(
    request: Request, admin: CurrentAdmin, db: SessionDep, services: ServicesDep
) -> Response:
    form = await request.form()
    slug = check_slug(db, str(form.get("slug", "")))
    try:
        rows = [c for i in range(CUSTOM_ROWS) if (c := condition_row(form, i)) is not None]
    except ValueError as error:
        raise HTTPException(status_code=400, detail=str(error)) from error
    if not rows:
        raise HTTPException(status_code=400, detail="give at least one condition a name")
    chosen = map_of_form(str(form.get("map_name", "")), str(form.get("map_text", "")))
    behaviour = behaviour_of_form(
        str(form.get("behaviour_text", "")), str(form.get("behaviour_description", "")), chosen
    )
    try:
        conditions = [c.on_map(*chosen) if chosen else c for c, _ in rows]
    except ValueError as error:
        raise HTTPException(status_code=400, detail=f"the map: {error}") from error
    if behaviour is not None:
        conditions = [c.teaching(behaviour) for c in conditions]
    try:
        experiment = create_experiment(
            db,
            slug,
            conditions,
            name=str(form.get("name", "")) or slug,
            study=str(form.get("study", "")) or None,
            completion_code=str(form.get("completion_code", "")) or None,
            completion_url=check_completion_url(str(form.get("completion_url", "")), services),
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
            "local_links": services.settings.local_links_notice,
            "monitor": monitor(db, services.sessions, experiment),
            "statuses": STATUSES,
            "exclusions": exclusion_counts(services, slug),
            "keys": keys_of(experiment.settings),
            "key_choices": US_LABELS,
            "consent": consent_of(experiment.settings),
            "consent_fields": FIELDS,
            "languages": LANGUAGES,
            "exclude_unfocused_s": unfocused_limit(experiment.settings),
            "language": language_of(experiment.settings),
            **bonus_context(db, experiment),
        },
    )


@router.get("/experiments/{slug}/consent-preview", response_class=HTMLResponse)
def consent_preview(
    request: Request, slug: Slug, admin: CurrentAdmin, db: SessionDep, services: ServicesDep
) -> HTMLResponse:
    """The consent page as participants see it, with the form switched off."""
    experiment = experiment_or_404(db, slug)
    shown, version = consent_shown(experiment, services.settings)
    return templates.TemplateResponse(
        request,
        "consent.html",
        {
            "preview": True,
            "token": "",
            "consent_html": Markup(shown),
            "consent_version": version,
            "journey": journey(experiment, "consent", services.settings),
            "device": DEVICE,
        },
    )


def exclusion_counts(services: Services, slug: str) -> dict[str, dict[str, int]]:
    """Exclusions by reason and condition, exactly as the analysis makes them."""

    tables = load_from_db(services.db.engine, slug, for_analysis=True)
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
    request: Request, slug: Slug, admin: CurrentAdmin, db: SessionDep, services: ServicesDep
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
    url = (
        check_completion_url(str(form["completion_url"]), services)
        if "completion_url" in form
        else experiment.completion_url
    )
    if url != experiment.completion_url:
        changes["completion_url"] = [experiment.completion_url, url]
        experiment.completion_url = url
    changes |= participant_texts(experiment, form)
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


def participant_texts(experiment: Experiment, form: Any) -> dict[str, Any]:
    """The keys, the language and the consent texts from the settings form (fields left out
    of the form keep their values); returns what changed, for the audit log."""
    changes: dict[str, Any] = {}
    settings = dict(experiment.settings)
    keys = keys_of(settings)
    if "reward_key" in form or "punish_key" in form:
        try:
            chosen = PressKeys(
                str(form.get("reward_key", keys.reward)), str(form.get("punish_key", keys.punish))
            )
        except ValueError as error:
            raise HTTPException(status_code=400, detail=str(error)) from error
        if chosen != keys:
            changes["feedback keys"] = [keys.to_dict(), chosen.to_dict()]
            settings["feedback_keys"] = chosen.to_dict()
    language = str(form.get("language", language_of(settings)))
    if language not in LANGUAGES:
        raise HTTPException(
            status_code=400, detail=f"language must be one of {', '.join(LANGUAGES)}"
        )
    if language != language_of(settings):
        changes["language"] = [language_of(settings), language]
        settings["language"] = language
    if "exclude_unfocused_s" in form:
        limit = unfocused_limit_of(str(form["exclude_unfocused_s"]))
        if limit != unfocused_limit(settings):
            changes["exclude without keyboard focus (s)"] = [unfocused_limit(settings), limit]
            settings["exclude_unfocused_s"] = limit
    consent = consent_of(settings)
    texts = {f.name: str(form[f"consent_{f.name}"]) for f in FIELDS if f"consent_{f.name}" in form}
    if texts:
        if any(len(t) > MAX_CONSENT_TEXT for t in texts.values()):
            raise HTTPException(
                status_code=400,
                detail=f"a consent text is longer than {MAX_CONSENT_TEXT} characters",
            )
        updated = edited(consent, {**consent.texts, **texts})
        if updated.version != consent.version:
            changes["consent version"] = [consent.version, updated.version]
            settings["consent"] = updated.to_dict()
    if changes:
        experiment.settings = settings  # a new dict: the JSON column sees the change
    return changes


MAX_CONSENT_TEXT = 5000


def unfocused_limit_of(text: str) -> float | None:
    """The form's exclusion of pages without keyboard focus: seconds ≥ 0, or empty for none."""
    if not text.strip():
        return None
    try:
        limit = float(text)
    except ValueError as error:
        raise HTTPException(
            status_code=400, detail=f"the keyboard-focus exclusion is not a number: {text!r}"
        ) from error
    if not math.isfinite(limit) or limit < 0:
        raise HTTPException(status_code=400, detail="the keyboard-focus exclusion must be ≥ 0 s")
    return limit


# --- data ------------------------------------------------------------------------------------


def condition_row(form: Any, i: int) -> tuple[ConditionSpec, int] | None:
    name = str(form.get(f"name_{i}", "")).strip()
    try:
        return read_condition(form, i)
    except (TypeError, ValueError) as error:
        raise ValueError(f"condition {name!r}: {error}") from error
