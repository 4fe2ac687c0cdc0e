"""The admin's performance bonuses: the experiment's rule (set while no participant has
consented), what each completed participant earned, and the platforms' bulk bonus lists."""

from __future__ import annotations

from collections.abc import Callable
from typing import Annotated

from fastapi import APIRouter, Form, HTTPException, Request
from fastapi.responses import Response
from sqlalchemy import select
from sqlalchemy.orm import Session

from app.admin.auth import CurrentAdmin, audit
from app.admin.common import back, client_ip, download, experiment_or_404
from app.bonuses import mturk_list, prolific_list, rule_fixed, update_bonuses
from app.services import ServicesDep, SessionDep, Slug
from kermitbot.study.bonuses import CURRENCIES, BonusRule, BonusRuleError, rule_of
from kermitbot.study.models import Bonus, Condition, Experiment, Participant

router = APIRouter(prefix="/admin")


def bonus_context(db: Session, experiment: Experiment) -> dict[str, object]:
    """What the experiment page shows of bonuses."""
    rows = db.execute(
        select(Participant, Bonus, Condition.name)
        .join(Bonus, Bonus.participant_id == Participant.id)
        .join(Condition, Condition.id == Bonus.condition_id)
        .where(Bonus.experiment_id == experiment.id)
        .order_by(Condition.name, Bonus.goals.desc(), Participant.id)
    ).all()
    return {
        "rule": rule_of(experiment.settings),
        "fixed": rule_fixed(db, experiment),
        "bonuses": rows,
        "currencies": CURRENCIES,
    }


@router.post("/experiments/{slug}/bonus")
def set_bonus_rule(
    request: Request,
    slug: Slug,
    admin: CurrentAdmin,
    db: SessionDep,
    kind: Annotated[str, Form()] = "none",
    amount: Annotated[str, Form(max_length=16)] = "",
    currency: Annotated[str, Form(max_length=3)] = "GBP",
    share: Annotated[str, Form(max_length=16)] = "",
    goals: Annotated[str, Form(max_length=16)] = "",
) -> Response:
    experiment = experiment_or_404(db, slug)
    before = rule_of(experiment.settings)
    if rule_fixed(db, experiment):
        raise HTTPException(
            status_code=409,
            detail="the bonus rule is fixed: participants have consented to it as it is",
        )
    try:
        rule = None if kind == "none" else BonusRule.of(kind, amount, currency, share, goals)
    except BonusRuleError as error:
        raise HTTPException(status_code=400, detail=str(error)) from error
    settings = {k: v for k, v in experiment.settings.items() if k != "bonus"}
    if rule is not None:
        settings["bonus"] = rule.to_dict()
    experiment.settings = settings
    audit(
        db,
        admin,
        "bonus-rule-changed",
        experiment.id,
        client_ip(request),
        before=before.to_dict() if before else None,
        after=rule.to_dict() if rule else None,
    )
    db.commit()
    return back(f"/admin/experiments/{slug}#bonus")


@router.post("/experiments/{slug}/bonus/compute")
def compute_bonuses(
    request: Request, slug: Slug, admin: CurrentAdmin, db: SessionDep, services: ServicesDep
) -> Response:
    """Compute every condition's bonuses again (final ones are kept)."""
    experiment = experiment_or_404(db, slug)
    for condition in experiment.conditions:
        update_bonuses(services.db, experiment.id, condition.id)
    audit(db, admin, "bonuses-computed", experiment.id, client_ip(request))
    db.commit()
    return back(f"/admin/experiments/{slug}#bonus")


BONUS_LISTS: dict[str, tuple[str, Callable[[Session, int], str], str]] = {
    "prolific.txt": ("prolific", prolific_list, "text/plain"),
    "mturk.csv": ("mturk", mturk_list, "text/csv"),
}
"""Each platform's list of final bonuses, by its file name."""


@router.get("/experiments/{slug}/bonus/{name}")
def bonus_list(
    request: Request, slug: Slug, name: str, admin: CurrentAdmin, db: SessionDep
) -> Response:
    if name not in BONUS_LISTS:
        raise HTTPException(status_code=404, detail=f"no bonus list {name!r}")
    platform, listed, media_type = BONUS_LISTS[name]
    experiment = experiment_or_404(db, slug)
    audit(db, admin, "bonuses-downloaded", experiment.id, client_ip(request), platform=platform)
    db.commit()
    suffix = name.rsplit(".", 1)[1]
    return download(listed(db, experiment.id), media_type, f"{slug}-{platform}-bonuses.{suffix}")
