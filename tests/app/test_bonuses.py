"""Performance bonuses on the server: told to participants in their language, computed as
they complete (final once their condition is complete), listed for Prolific and MTurk, and
the rule fixed once someone has consented to it."""

from __future__ import annotations

import math
from collections.abc import Iterator
from decimal import Decimal

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import delete, func, select, update

from app.bonuses import update_bonuses
from app.main import create_app
from kermitbot.simulation.study import simulate_experiment
from kermitbot.study.bonuses import BonusRule
from kermitbot.study.database import Database, upgrade_schema
from kermitbot.study.models import (
    Bonus,
    Condition,
    Credit,
    Experiment,
    Participant,
    Press,
    Run,
    utcnow,
)

from .factories import create_short_experiment, enter, log_in, services
from .settings_for_tests import make_settings

PER_CONDITION = 4
RULE = {"kind": "rank", "amount": "1.00", "currency": "GBP", "share": "50"}


def set_rule(client: TestClient, csrf: str, slug: str, **fields: str) -> int:
    response = client.post(
        f"/admin/experiments/{slug}/bonus",
        data={**fields, "csrf": csrf},
        follow_redirects=False,
    )
    return response.status_code


def test_participants_are_told_the_rule_on_consent_and_instructions(database_url: str) -> None:
    settings = make_settings(database_url)
    with TestClient(create_app(settings)) as client:
        csrf = log_in(client)
        create_short_experiment(client)
        assert set_rule(client, csrf, "short", **RULE) == 303
        token = enter(client, "short", PROLIFIC_PID="p1", STUDY_ID="s", SESSION_ID="x")
        consent = client.get(f"/p/{token}").text
        assert "the best 50% of trainers in your group" in consent and "£1.00" in consent
        client.post(f"/p/{token}/consent", data={"agree": "yes"})
        first = client.get(f"/p/{token}/instructions/1").text
        assert 'id="bonus"' in first and "£1.00" in first
        # in German, with the number and currency as German readers write them
        page = client.get("/admin/experiments/short").text
        assert 'id="bonus-fixed"' in page  # p1 consented: the rule is what they were told
        with services(client).db.transaction() as db:
            experiment = db.scalar(select(Experiment).where(Experiment.slug == "short"))
            assert experiment is not None
            experiment.settings = {**experiment.settings, "language": "de"}
        other = enter(client, "short", PROLIFIC_PID="p2", STUDY_ID="s", SESSION_ID="y")
        german = client.get(f"/p/{other}").text
        assert "Die besten 50\xa0% der Trainerinnen und Trainer" in german and "1,00\xa0£" in german


def test_the_rule_is_refused_once_someone_consented_and_checked_before(
    database_url: str,
) -> None:
    with TestClient(create_app(make_settings(database_url))) as client:
        csrf = log_in(client)
        create_short_experiment(client)
        assert set_rule(client, csrf, "short", **{**RULE, "share": "0"}) == 400
        assert set_rule(client, csrf, "short", kind="threshold", amount="0.5", goals="3") == 303
        assert set_rule(client, csrf, "short", **RULE) == 303  # changed before anyone saw it
        token = enter(client, "short", PROLIFIC_PID="p1", STUDY_ID="s", SESSION_ID="x")
        client.post(f"/p/{token}/consent", data={"agree": "yes"})
        assert set_rule(client, csrf, "short", kind="none") == 409
        assert set_rule(client, csrf, "short", **{**RULE, "amount": "2.00"}) == 409
        with services(client).db.session() as db:
            experiment = db.scalar(select(Experiment).where(Experiment.slug == "short"))
            assert experiment is not None and experiment.settings["bonus"]["amount"] == "1.00"


@pytest.fixture
def pilot(database_url: str) -> Iterator[Database]:
    """A study whose participants trained (simulated sessions, turned into Prolific
    participants who have reached the survey), with a rank rule: half of each condition."""
    upgrade_schema(database_url)
    db = Database(database_url)
    simulate_experiment(db, "failure-state", PER_CONDITION, "crowd", 3, slug="b", progress=False)
    with db.transaction() as session:
        experiment = session.scalar(select(Experiment).where(Experiment.slug == "b"))
        assert experiment is not None
        rule = BonusRule.of("rank", "1.00", "GBP", "50")
        experiment.settings = {**experiment.settings, "bonus": rule.to_dict()}
        session.execute(
            update(Condition)
            .where(Condition.experiment_id == experiment.id)
            .values(target_participants=PER_CONDITION)
        )
        for p in session.scalars(select(Participant).order_by(Participant.id)):
            p.simulated, p.platform, p.prolific_pid = False, "prolific", f"PID{p.id}"
            p.stage, p.completed_at, p.consented_at = "survey", None, utcnow()
            if p.id % 2:  # and every other one from MTurk
                p.platform, p.prolific_pid = "mturk", None
                p.worker_id, p.assignment_id = f"W{p.id}", f"A{p.id}"
        # the condition's best trainer presses nothing: the analysis excludes them
        first = session.scalars(select(Condition).order_by(Condition.id)).first()
        assert first is not None
        best = session.scalars(
            select(Run)
            .join(Participant)
            .where(Participant.condition_id == first.id, Run.phase == "training")
            .order_by(Run.goals.desc())
        ).first()
        assert best is not None and best.goals > 0
        session.execute(delete(Credit).where(Credit.run_id == best.id))
        session.execute(delete(Press).where(Press.run_id == best.id))
    yield db
    db.dispose()


def expected_earners(db: Database, condition_id: int) -> set[int]:
    """Half of the condition's compliant trainers, ties at the cut included, written out
    from the stored runs (failure-state's window is the whole run)."""
    with db.session() as session:
        runs = session.execute(
            select(Run.participant_id, Run.goals, Run.steps, Run.id)
            .join(Participant)
            .where(Participant.condition_id == condition_id, Run.phase == "training")
        ).all()
        presses = dict(
            session.execute(select(Press.run_id, func.count()).group_by(Press.run_id)).all()
        )
    compliant = [
        (pid, goals) for pid, goals, steps, rid in runs if 100 * presses.get(rid, 0) / steps >= 2
    ]
    places = math.ceil(0.5 * len(compliant))
    cutoff = sorted((g for _, g in compliant), reverse=True)[places - 1]
    return {pid for pid, goals in compliant if goals >= cutoff and goals > 0}


def test_bonuses_are_computed_as_participants_complete_and_listed_for_prolific(
    pilot: Database, database_url: str
) -> None:
    with pilot.session() as session:
        tokens = session.execute(
            select(Participant.token, Participant.condition_id).order_by(Participant.id)
        ).all()
        conditions = list(session.scalars(select(Condition.id).order_by(Condition.id)))
    with TestClient(create_app(make_settings(database_url))) as client:
        client.post(f"/p/{tokens[0][0]}/survey", data={})
        with services(client).db.session() as session:
            provisional = session.scalars(select(Bonus)).all()
            assert [b.final for b in provisional] == [False]  # 1 of 4: the rank may change
        for token, _ in tokens[1:]:
            assert "Thank you" in client.post(f"/p/{token}/survey", data={}).text
        csrf = log_in(client)
        page = client.get("/admin/experiments/b").text
        listed = client.get("/admin/experiments/b/bonus/prolific.txt")
        mturk = client.get("/admin/experiments/b/bonus/mturk.csv").text
        assert csrf
    with pilot.session() as session:
        bonuses = {b.participant_id: b for b in session.scalars(select(Bonus))}
    assert len(bonuses) == len(tokens) and all(b.final for b in bonuses.values())
    earning: set[int] = set()
    for condition_id in conditions:
        expected = expected_earners(pilot, condition_id)
        assert expected  # every condition pays someone
        paid = {
            p for p, b in bonuses.items() if b.condition_id == condition_id and b.amount == "1.00"
        }
        assert paid == expected
        earning |= paid
    assert all(b.amount in ("1.00", "0.00") for b in bonuses.values())
    lines = listed.text.splitlines()
    assert lines == [f"PID{p},1.00" for p in sorted(earning) if p % 2 == 0]
    assert listed.headers["content-disposition"].endswith('b-prolific-bonuses.txt"')
    assert mturk.splitlines() == ["WorkerId,AssignmentId,BonusAmount"] + [
        f"W{p},A{p},1.00" for p in sorted(earning) if p % 2
    ]
    assert len(mturk.splitlines()) > 1 and lines  # both platforms are paid
    assert 'id="bonus-table"' in page and page.count("final") >= len(tokens)
    paid_total = sum(Decimal(line.split(",")[-1]) for line in lines + mturk.splitlines()[1:])
    assert paid_total == len(earning)


def test_simulated_participants_never_get_a_bonus(database_url: str) -> None:
    upgrade_schema(database_url)
    db = Database(database_url)
    simulate_experiment(db, "failure-state", 2, "crowd", 5, slug="s", progress=False)
    with db.transaction() as session:
        experiment = session.scalar(select(Experiment).where(Experiment.slug == "s"))
        assert experiment is not None
        rule = BonusRule.of("threshold", "1.00", "GBP", goals="1")
        experiment.settings = {**experiment.settings, "bonus": rule.to_dict()}
        ids = [(experiment.id, c.id) for c in experiment.conditions]
        most = session.scalar(select(func.max(Run.goals)))
        assert most is not None and most > 0  # they did reach the water
    for experiment_id, condition_id in ids:
        update_bonuses(db, experiment_id, condition_id)
    with db.session() as session:
        assert session.scalar(select(func.count()).select_from(Bonus)) == 0
    db.dispose()
