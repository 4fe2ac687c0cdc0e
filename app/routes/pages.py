"""The participant's pages: entry link, consent, instructions, task, survey, completion."""

from __future__ import annotations

from typing import Annotated, Any
from urllib.parse import quote

from babel.numbers import format_decimal
from fastapi import APIRouter, BackgroundTasks, Form, HTTPException, Request
from fastapi.responses import HTMLResponse, RedirectResponse, Response
from fastapi.templating import Jinja2Templates
from markupsafe import Markup
from pydantic import BaseModel
from sqlalchemy import select, text
from sqlalchemy.orm import Session

from agent.behaviours import TargetBehaviour
from agent.gridworld import TaskSpec
from app.bonuses import after_completion, bonus_text
from app.consent import consent_of, digest
from app.flow import LIVE_STAGES, NewcomerLimit, advance, enter_study, record_event, refuse
from app.links import MTURK_HOSTS, safe_link
from app.live.protocol import grid_description, page_constants
from app.progress import Progress, progress
from app.services import ServicesDep, SessionDep, Slug, Token
from app.settings import Settings
from kermitbot.study.bonuses import rule_of
from kermitbot.study.experiments import practice_length
from kermitbot.study.files import ROOT
from kermitbot.study.i18n import N_, gettext, install, language_of, use_language
from kermitbot.study.models import Experiment, Participant, Refusal, SurveyAnswer, utcnow
from kermitbot.study.press_keys import keys_of
from kermitbot.study.survey import MAX_ANSWER, questions_of, read_answers

router = APIRouter()
templates = Jinja2Templates(directory=str(ROOT / "templates"))
install(templates.env)

INSTRUCTION_PAGES = 4


class DeviceRequirement(BaseModel):
    """What the task needs of a participant's device (as Prolific studies declare it): a
    keyboard and a pointer, not a touch screen only, and a window that fits the maze."""

    min_width: int = 900
    min_height: int = 600


DEVICE = DeviceRequirement()
DEVICE_REFUSALS = {
    "touch-only": (
        N_("Please use a computer"),
        N_(
            "This study needs a computer with a keyboard: you teach the robot with two keys. "
            "It cannot be done on a phone or a tablet. Thank you for your interest."
        ),
    ),
    "small-window": (
        N_("Please make the window larger"),
        N_(
            "The maze needs a window of at least {min_width} × {min_height} pixels. Please "
            "enlarge this window (or use a larger screen); the study continues once it fits."
        ),
    ),
}
PROLIFIC_COMPLETE = "https://app.prolific.com/submissions/complete"
PROLIFIC_RETURN_AFTER_S = 10
"""A finished Prolific participant is sent back after this long (the code stays on screen)."""
REFUSALS = {
    "unknown": (
        N_("Study not found"),
        N_("This link does not lead to a study. Please check the link you were given."),
    ),
    "paused": (
        N_("Not accepting participants now"),
        N_("This study is not accepting participants at the moment. Please try again later."),
    ),
    "closed": (
        N_("Study closed"),
        N_(
            "This study has finished and is no longer accepting participants. "
            "Thank you for your interest."
        ),
    ),
    "preview": (
        N_("Kermitbot study"),
        N_(
            "Accept the task to begin. You will teach a small robot to find water by rewarding "
            "and punishing it; it takes about 15 minutes."
        ),
    ),
    "repeat": (
        N_("Thank you"),
        N_(
            "Our records show that you have already taken part in this study, so you cannot take "
            "part again. Thank you for your interest."
        ),
    ),
    "other-experiment": (
        N_("Thank you"),
        N_(
            "Our records show that you have already taken part in a related study, so you cannot "
            "take part in this one. Thank you for your interest."
        ),
    ),
    "identity-unconfirmed": (
        N_("Please continue in your first browser"),
        N_(
            "This study was started with your ID in another browser or window. Please continue "
            "it there, or open it again from the study's page on your recruiting site. If you "
            "think this is a mistake, please contact the researcher."
        ),
    ),
    "rate-limited": (
        N_("Please try again later"),
        N_(
            "Many people have started this study from your network in a short time. Please try "
            "again in a while."
        ),
    ),
    "abandoned": (
        N_("Session ended"),
        N_("This session ended because the page was away for too long. Thank you for your time."),
    ),
}


def message_page(
    request: Request, reason: str, status: int = 200, experiment: Experiment | None = None
) -> HTMLResponse:
    use_language(language_of(experiment.settings) if experiment else "en")
    title, body = REFUSALS[reason]
    return templates.TemplateResponse(
        request,
        "message.html",
        {"title": gettext(title), "body": gettext(body)},
        status_code=status,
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


def journey(experiment: Experiment, stage: str, settings: Settings) -> Progress:
    """The participant's progress bar; the training is as long as the longest condition's."""
    longest = max((c.max_steps for c in experiment.conditions), default=0)
    practice = settings.practice_steps or practice_length(experiment.settings)
    return progress(stage, settings.step_ms / 1000, practice, longest)


def taught(experiment: Experiment) -> tuple[TargetBehaviour | None, TaskSpec]:
    """What the experiment's trainers teach (None: the water), and its task (all conditions
    share one map and one behaviour)."""
    task = TaskSpec.from_dict(experiment.conditions[0].run_spec["task"])
    return task.behaviour, task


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
        services.metrics.refused(entry.refusal or "unknown")
        return message_page(request, entry.refusal or "unknown", 200, experiment)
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
    use_language(language_of(experiment.settings))
    context: dict[str, Any] = {"token": token, "experiment": experiment, "participant": participant}
    stage = participant.stage
    if stage in ("consent", *LIVE_STAGES, "survey"):
        context["journey"] = journey(experiment, stage, services.settings)
    if stage == "consent":
        shown, version = consent_shown(experiment, services.settings)
        context |= {
            "consent_html": Markup(shown),
            "consent_version": version,
            "changed": request.query_params.get("changed") == "1",
            "device": DEVICE,
        }
        return templates.TemplateResponse(request, "consent.html", context)
    if stage == "instructions":
        return RedirectResponse(f"/p/{token}/instructions/1", status_code=303)
    if stage in LIVE_STAGES:
        context["pit"] = experiment.settings.get("instruction_variant") == "pit"
        context["keys"] = keys_of(experiment.settings)
        context["behaviour"] = taught(experiment)[0]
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
    return message_page(request, "abandoned", experiment=experiment)


def consent_shown(experiment: Experiment, settings: Settings) -> tuple[str, int]:
    """The consent text exactly as the page shows it (in the experiment's language), and its
    version."""
    use_language(language_of(experiment.settings))
    consent = consent_of(experiment.settings)
    minutes = journey(experiment, "consent", settings).parts[0].minutes_left
    bonus = bonus_text(rule_of(experiment.settings), language_of(experiment.settings))
    shown = templates.get_template("_consent_text.html").render(
        consent=consent, minutes=minutes, bonus=bonus
    )
    return shown, consent.version


@router.post("/p/{token}/consent")
def give_consent(
    token: Token,
    db: SessionDep,
    services: ServicesDep,
    agree: Annotated[str, Form()] = "",
    version: Annotated[str, Form(max_length=12)] = "",
) -> Response:
    participant = participant_or_404(db, token)
    if participant.stage == "consent":
        if agree != "yes":
            raise HTTPException(status_code=400, detail="please tick the box to agree")
        experiment = experiment_of(db, participant)
        shown, current = consent_shown(experiment, services.settings)
        if version and version != str(current):  # agreed to a text that has since changed
            return RedirectResponse(f"/p/{token}?changed=1", status_code=303)
        participant.consented_at = utcnow()
        participant.consent_version = current
        participant.consent_sha256 = digest(shown)
        record_event(db, participant, "consent", detail={"version": current})
        advance(db, participant, "instructions")
        db.commit()
    return to_stage(token)


DEVICE_PROBLEM = "^(touch-only|small-window)$"


@router.post("/p/{token}/device")
def device_refused(
    request: Request,
    token: Token,
    db: SessionDep,
    reason: Annotated[str, Form(pattern=DEVICE_PROBLEM)],
    width: Annotated[int, Form(ge=0, le=100_000)] = 0,
    height: Annotated[int, Form(ge=0, le=100_000)] = 0,
) -> dict[str, str]:
    """The consent page's word that this device cannot take part (``DEVICE``): recorded as
    a refusal before consent. The participant stays at consent, so a window made larger (or
    the link opened on a computer) continues."""
    participant = participant_or_404(db, token)
    experiment = experiment_of(db, participant)
    recorded = db.scalar(
        select(Refusal.id).where(
            Refusal.participant_id == participant.id, Refusal.reason == f"device-{reason}"
        )
    )
    if participant.stage == "consent" and recorded is None:  # once, however often it is sent
        refuse(
            db,
            experiment,
            f"device-{reason}",
            {"width": str(width), "height": str(height)},
            request.headers.get("user-agent"),
            participant=participant,
        )
        db.commit()
    use_language(language_of(experiment.settings))
    title, body = DEVICE_REFUSALS[reason]
    return {"title": gettext(title), "body": gettext(body).format(**DEVICE.model_dump())}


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
    behaviour, task = taught(experiment)
    use_language(language_of(experiment.settings))
    return templates.TemplateResponse(
        request,
        "instructions.html",
        {
            "token": token,
            "page": page,
            "pages": INSTRUCTION_PAGES,
            "pit": experiment.settings.get("instruction_variant") == "pit",
            "keys": keys_of(experiment.settings),
            "note": consent_of(experiment.settings).instructions_note(),
            "bonus": bonus_text(rule_of(experiment.settings), language_of(experiment.settings)),
            "behaviour": behaviour,
            "behaviour_picture": {
                "map": grid_description(task.grid, task.pit),
                "wanted": behaviour.to_dict()["wanted"],
            }
            if behaviour
            else None,
            "step_seconds": format_decimal(
                services.settings.step_ms / 1000, locale=language_of(experiment.settings)
            ),
            "journey": journey(experiment, "instructions", services.settings),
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
async def submit_survey(
    request: Request,
    token: Token,
    db: SessionDep,
    services: ServicesDep,
    background: BackgroundTasks,
) -> Response:
    participant = participant_or_404(db, token)
    if participant.stage == "survey":
        experiment = db.get(Experiment, participant.experiment_id)
        assert experiment is not None
        answers = read_answers(questions_of(experiment.settings), await request.form())
        for key, answer in answers.items():
            db.add(SurveyAnswer(participant_id=participant.id, question=key, answer=answer))
        advance(db, participant, "complete")
        db.commit()
        # after the answer is sent: the participant never waits for the bonus's ranking
        background.add_task(after_completion, services.db, participant.id)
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
        return {"code": code, "redirect_url": url, "redirect_after_s": PROLIFIC_RETURN_AFTER_S}
    if participant.platform == "mturk":
        submit_to = safe_link(participant.turk_submit_to, MTURK_HOSTS)
        base = (submit_to or "https://www.mturk.com").rstrip("/")
        return {
            "code": code,
            "mturk_action": f"{base}/mturk/externalSubmit",
            "assignment_id": participant.assignment_id,
        }
    return {"code": code}
