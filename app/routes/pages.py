"""The participant's pages: entry link, consent, instructions, task, survey, completion."""

from __future__ import annotations

from typing import Annotated, Any
from urllib.parse import quote

from fastapi import APIRouter, Form, HTTPException, Request
from fastapi.responses import HTMLResponse, RedirectResponse, Response
from fastapi.templating import Jinja2Templates
from sqlalchemy import select, text
from sqlalchemy.orm import Session

from app.db.models import Experiment, Participant, SurveyAnswer, utcnow
from app.flow import LIVE_STAGES, NewcomerLimit, advance, enter_study, record_event
from app.links import MTURK_HOSTS, safe_link
from app.protocol import page_constants
from app.services import ServicesDep, SessionDep, Slug, Token
from app.settings import ROOT
from app.survey import MAX_ANSWER, questions_of, read_answers

router = APIRouter()
templates = Jinja2Templates(directory=str(ROOT / "templates"))

INSTRUCTION_PAGES = 4
PROLIFIC_COMPLETE = "https://app.prolific.com/submissions/complete"
REFUSALS = {
    "unknown": (
        "Study not found",
        "This link does not lead to a study. Please check the link you were given.",
    ),
    "paused": (
        "Not accepting participants now",
        "This study is not accepting participants at the moment. Please try again later.",
    ),
    "closed": (
        "Study closed",
        "This study has finished and is no longer accepting participants. "
        "Thank you for your interest.",
    ),
    "preview": (
        "Kermitbot study",
        "Accept the task to begin. You will teach a small robot to find water by rewarding "
        "and punishing it; it takes about 15 minutes.",
    ),
    "repeat": (
        "Thank you",
        "Our records show that you have already taken part in this study, so you cannot take "
        "part again. Thank you for your interest.",
    ),
    "other-experiment": (
        "Thank you",
        "Our records show that you have already taken part in a related study, so you cannot "
        "take part in this one. Thank you for your interest.",
    ),
    "identity-unconfirmed": (
        "Please continue in your first browser",
        "This study was started with your ID in another browser or window. Please continue "
        "it there, or open it again from the study's page on your recruiting site. If you "
        "think this is a mistake, please contact the researcher.",
    ),
    "rate-limited": (
        "Please try again later",
        "Many people have started this study from your network in a short time. Please try "
        "again in a while.",
    ),
    "abandoned": (
        "Session ended",
        "This session ended because the page was away for too long. Thank you for your time.",
    ),
}


def message_page(request: Request, reason: str, status: int = 200) -> HTMLResponse:
    title, body = REFUSALS[reason]
    return templates.TemplateResponse(
        request, "message.html", {"title": title, "body": body}, status_code=status
    )


def participant_or_404(db: Session, token: str) -> Participant:
    participant = db.scalar(select(Participant).where(Participant.token == token))
    if participant is None:
        raise HTTPException(status_code=404, detail="unknown participant link")
    return participant


def experiment_of(db: Session, participant: Participant) -> Experiment:
    experiment = db.get(Experiment, participant.experiment_id)
    assert experiment is not None
    return experiment


def to_stage(token: str) -> RedirectResponse:
    return RedirectResponse(f"/p/{token}", status_code=303)


@router.get("/healthz")
def healthz(db: SessionDep) -> dict[str, str]:
    db.execute(text("SELECT 1"))
    return {"status": "ok"}


@router.get("/", response_class=HTMLResponse)
def home(request: Request) -> HTMLResponse:
    return templates.TemplateResponse(
        request,
        "message.html",
        {
            "title": "Kermitbot",
            "body": "Kermitbot study server. Participants arrive by their study's link.",
        },
    )


@router.get("/study/{slug}", response_class=HTMLResponse)
def enter(request: Request, slug: Slug, db: SessionDep, services: ServicesDep) -> Response:
    experiment = db.scalar(select(Experiment).where(Experiment.slug == slug))
    if experiment is None:
        return message_page(request, "unknown", 404)
    params = dict(request.query_params)
    cookie = f"kb_{experiment.id}"
    entry = enter_study(
        db,
        experiment,
        params,
        request.headers.get("user-agent"),
        services.settings.secret_key,
        resume_token=request.cookies.get(cookie),
        address=request.client.host if request.client else None,
        newcomers=NewcomerLimit(
            services.settings.newcomers_per_address, services.settings.newcomer_window_s
        ),
    )
    db.commit()
    if entry.participant is None:
        return message_page(request, entry.refusal or "unknown", 200)
    response = to_stage(entry.participant.token)
    response.set_cookie(
        cookie, entry.participant.token, httponly=True, samesite="lax", max_age=7 * 86400
    )
    return response


@router.get("/p/{token}", response_class=HTMLResponse)
def stage_page(request: Request, token: Token, db: SessionDep, services: ServicesDep) -> Response:
    participant = participant_or_404(db, token)
    experiment = experiment_of(db, participant)
    participant.last_seen_at = utcnow()
    db.commit()
    context: dict[str, Any] = {"token": token, "experiment": experiment, "participant": participant}
    stage = participant.stage
    if stage == "consent":
        return templates.TemplateResponse(request, "consent.html", context)
    if stage == "instructions":
        return RedirectResponse(f"/p/{token}/instructions/1", status_code=303)
    if stage in LIVE_STAGES:
        context["pit"] = experiment.settings.get("instruction_variant") == "pit"
        context["protocol"] = page_constants()
        return templates.TemplateResponse(request, "task.html", context)
    if stage == "survey":
        return templates.TemplateResponse(
            request,
            "survey.html",
            {**context, "questions": questions_of(experiment.settings), "max_answer": MAX_ANSWER},
        )
    if stage == "complete":
        return templates.TemplateResponse(
            request,
            "complete.html",
            {**context, **completion(participant, experiment, services.settings.completion_hosts)},
        )
    return message_page(request, "abandoned")


@router.post("/p/{token}/consent")
def give_consent(token: Token, db: SessionDep, agree: Annotated[str, Form()] = "") -> Response:
    participant = participant_or_404(db, token)
    if participant.stage == "consent":
        if agree != "yes":
            raise HTTPException(status_code=400, detail="please tick the box to agree")
        participant.consented_at = utcnow()
        record_event(db, participant, "consent")
        advance(db, participant, "instructions")
        db.commit()
    return to_stage(token)


@router.get("/p/{token}/instructions/{page}", response_class=HTMLResponse)
def instructions(
    request: Request, token: Token, page: int, db: SessionDep, services: ServicesDep
) -> Response:
    participant = participant_or_404(db, token)
    if participant.stage != "instructions":
        return to_stage(token)
    if not 1 <= page <= INSTRUCTION_PAGES:
        raise HTTPException(status_code=404, detail="no such instruction page")
    experiment = experiment_of(db, participant)
    record_event(db, participant, "instruction-page", detail={"page": page})
    db.commit()
    return templates.TemplateResponse(
        request,
        "instructions.html",
        {
            "token": token,
            "page": page,
            "pages": INSTRUCTION_PAGES,
            "pit": experiment.settings.get("instruction_variant") == "pit",
            "step_seconds": f"{services.settings.step_ms / 1000:g}",
        },
    )


@router.post("/p/{token}/instructions")
def finish_instructions(token: Token, db: SessionDep) -> Response:
    participant = participant_or_404(db, token)
    if participant.stage == "instructions":
        advance(db, participant, "control")
        db.commit()
    return to_stage(token)


@router.post("/p/{token}/survey")
async def submit_survey(request: Request, token: Token, db: SessionDep) -> Response:
    participant = participant_or_404(db, token)
    if participant.stage == "survey":
        experiment = db.get(Experiment, participant.experiment_id)
        assert experiment is not None
        answers = read_answers(questions_of(experiment.settings), await request.form())
        for key, answer in answers.items():
            db.add(SurveyAnswer(participant_id=participant.id, question=key, answer=answer))
        advance(db, participant, "complete")
        db.commit()
    return to_stage(token)


def completion(
    participant: Participant, experiment: Experiment, hosts: list[str]
) -> dict[str, Any]:
    """Where a finished participant goes: only safe links (``app.links``); an unsafe one
    stored before links were checked, or sent in a crafted study link, falls back to the
    platform's own."""
    code = experiment.completion_code
    if participant.platform == "prolific":
        url = (
            safe_link(experiment.completion_url, hosts)
            or f"https://app.prolific.com/submissions/complete?cc={quote(code)}"
        )
        return {"code": code, "redirect_url": url}
    if participant.platform == "mturk":
        submit_to = safe_link(participant.turk_submit_to, MTURK_HOSTS)
        base = (submit_to or "https://www.mturk.com").rstrip("/")
        return {
            "code": code,
            "mturk_action": f"{base}/mturk/externalSubmit",
            "assignment_id": participant.assignment_id,
        }
    return {"code": code}
