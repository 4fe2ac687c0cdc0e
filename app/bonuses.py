"""Bonuses on a running server: computed when a participant completes (their condition's
rank bonuses again, as more complete, and for good once the condition reaches its target),
told to participants, listed for the platforms' bulk bonus pages.

The rule and who earns under it are ``kermitbot.study.bonuses``; the measure is the
analysis' own (``analysis.metrics``: goals within the experiment's analysis window, and its
exclusions), so that a bonus pays exactly what the results count.
"""

from __future__ import annotations

import csv
import io
import logging
from decimal import Decimal

from babel.numbers import format_currency, format_percent
from sqlalchemy import delete, func, select
from sqlalchemy.orm import Session

from analysis.data import load_from_db
from analysis.metrics import participant_metrics, window_for
from kermitbot.study.bonuses import BonusRule, Trainer, earners, rule_of
from kermitbot.study.database import Database
from kermitbot.study.i18n import N_, gettext
from kermitbot.study.models import Bonus, Condition, Experiment, Participant, utcnow

log = logging.getLogger(__name__)

ZERO = "0.00"


def rule_fixed(session: Session, experiment: Experiment) -> bool:
    """Has a participant (not a simulated one) consented under the current rule? Then it is
    what they were told, and it may no longer change."""
    consented = session.scalar(
        select(func.count())
        .select_from(Participant)
        .where(
            Participant.experiment_id == experiment.id,
            Participant.simulated.is_(False),
            Participant.consented_at.is_not(None),
        )
    )
    return bool(consented)


def update_bonuses(db: Database, experiment_id: int, condition_id: int) -> None:
    """Compute the bonuses of the condition's completed participants, keeping any that are
    final (a final bonus is never withdrawn or changed)."""
    with db.transaction() as session:
        experiment = session.get(Experiment, experiment_id)
        condition = session.get(Condition, condition_id)
        if experiment is None or condition is None:
            return
        rule = rule_of(experiment.settings)
        if rule is None:
            return
        slug, target = experiment.slug, condition.target_participants
    tables = load_from_db(db.engine, slug, for_analysis=True)
    window = window_for(tables.experiment.get("preset"), tables["conditions"])
    completed = {
        p["id"]
        for p in tables["participants"]
        if p["condition_id"] == condition_id and p["stage"] == "complete" and not p["simulated"]
    }
    trainers = [
        Trainer(m.participant_id, m.episodes_finished, m.excluded is None)
        for m in participant_metrics(tables, window, include_simulated=False)
        if m.participant_id in completed
    ]
    earning = earners(rule, trainers)
    final = len(completed) >= target > 0 or rule.kind == "threshold"
    with db.transaction() as session:
        kept = set(
            session.scalars(
                select(Bonus.participant_id).where(
                    Bonus.condition_id == condition_id, Bonus.final.is_(True)
                )
            )
        )
        session.execute(
            delete(Bonus).where(Bonus.condition_id == condition_id, Bonus.final.is_(False))
        )
        for trainer in trainers:
            if trainer.participant_id in kept:
                continue
            session.add(
                Bonus(
                    participant_id=trainer.participant_id,
                    experiment_id=experiment_id,
                    condition_id=condition_id,
                    rule_version=rule.version,
                    amount=str(rule.amount) if trainer.participant_id in earning else ZERO,
                    currency=rule.currency,
                    goals=trainer.goals,
                    final=final,
                    computed_at=utcnow(),
                )
            )


def after_completion(db: Database, participant_id: int) -> None:
    """Called once a participant has completed; a failure is logged, never the
    participant's problem (the admin page can compute again)."""
    try:
        with db.session() as session:
            participant = session.get(Participant, participant_id)
            if participant is None or participant.simulated or participant.condition_id is None:
                return
            experiment_id, condition_id = participant.experiment_id, participant.condition_id
        update_bonuses(db, experiment_id, condition_id)
    except Exception:
        log.exception(
            "bonuses after participant %s completed could not be computed", participant_id
        )


RANK_TEXT = N_(
    "Bonus: the best {share} of trainers in your group, by how often Kermitbot finds the "
    "water, earn an extra {amount}, paid after the study."
)
THRESHOLD_TEXT = N_(
    "Bonus: if Kermitbot finds the water at least {goals} times while you train it, you "
    "earn an extra {amount}, paid after the study."
)


def bonus_text(rule: BonusRule | None, language: str) -> str | None:
    """The rule as participants are told it, in their language (the current one)."""
    if rule is None:
        return None
    amount = format_currency(rule.amount, rule.currency, locale=language)
    if rule.kind == "rank":
        assert rule.share is not None
        share = format_percent(rule.share, locale=language)
        return gettext(RANK_TEXT).format(share=share, amount=amount)
    return gettext(THRESHOLD_TEXT).format(goals=rule.goals, amount=amount)


def payable(session: Session, experiment_id: int) -> list[tuple[Participant, Bonus]]:
    """Final bonuses above zero, with their participants, in participant order."""
    rows = session.execute(
        select(Participant, Bonus)
        .join(Bonus, Bonus.participant_id == Participant.id)
        .where(Bonus.experiment_id == experiment_id, Bonus.final.is_(True), Bonus.amount != ZERO)
        .order_by(Participant.id)
    ).all()
    return [(p, b) for p, b in rows if Decimal(b.amount) > 0]


def prolific_list(session: Session, experiment_id: int) -> str:
    """Prolific's bulk bonus list: one ``participant id,amount`` line each."""
    return "".join(
        f"{p.prolific_pid},{b.amount}\n"
        for p, b in payable(session, experiment_id)
        if p.platform == "prolific" and p.prolific_pid
    )


def mturk_list(session: Session, experiment_id: int) -> str:
    """Worker, assignment and amount, a row each (for MTurk's SendBonus, one call a row)."""
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(["WorkerId", "AssignmentId", "BonusAmount"])
    for p, b in payable(session, experiment_id):
        if p.platform == "mturk" and p.worker_id and p.assignment_id:
            writer.writerow([p.worker_id, p.assignment_id, b.amount])
    return out.getvalue()
