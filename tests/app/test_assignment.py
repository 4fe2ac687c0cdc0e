"""Balanced assignment: fewest active + completed, random among ties, every decision recorded."""

from __future__ import annotations

from collections import Counter

from fastapi.testclient import TestClient
from sqlalchemy import select

from app.flow import assign_condition, release_assignment
from kermitbot.study.models import Assignment, Condition

from .factories import create_short_experiment, enter, participant, services


def test_assignment_balances_and_records_its_inputs(client: TestClient) -> None:
    create_short_experiment(client)
    tokens = [enter(client, "short", PROLIFIC_PID=f"p{i}") for i in range(6)]
    chosen = []
    with services(client).db.transaction() as db:
        for token in tokens:
            chosen.append(assign_condition(db, participant(db, token)).name)
    assert Counter(chosen) == {"vi-0.99": 3, "avi-0.99": 3}
    with services(client).db.session() as db:
        decisions = db.scalars(select(Assignment).order_by(Assignment.id)).all()
        assert decisions[0].counts == {"vi-0.99": 0, "avi-0.99": 0}
        assert sorted(decisions[0].candidates) == ["avi-0.99", "vi-0.99"]
        assert sorted(decisions[1].candidates) == [
            n for n in ["avi-0.99", "vi-0.99"] if n != chosen[0]
        ]
        assert sum(decisions[2].counts.values()) == 2


def test_released_slot_is_offered_again(client: TestClient) -> None:
    create_short_experiment(client)
    a, b, c = (enter(client, "short", PROLIFIC_PID=f"q{i}") for i in range(3))
    with services(client).db.transaction() as db:
        first = assign_condition(db, participant(db, a))
        second = assign_condition(db, participant(db, b))
        assert first.id != second.id
        release_assignment(db, participant(db, a))
        third = assign_condition(db, participant(db, c))
        assert third.id == first.id  # the abandoned slot was released


def test_assignment_is_stable_for_a_participant(client: TestClient) -> None:
    create_short_experiment(client)
    token = enter(client, "short", PROLIFIC_PID="same")
    with services(client).db.transaction() as db:
        p = participant(db, token)
        assert assign_condition(db, p).id == assign_condition(db, p).id
        assert len(db.scalars(select(Assignment)).all()) == 1
        assert db.get(Condition, p.condition_id) is not None


def test_the_balanced_rule_draws_among_the_fewest() -> None:
    from dataclasses import dataclass

    from kermitbot.study.assignment import balanced_choice

    @dataclass
    class C:
        name: str

    a, b, c = C("a"), C("b"), C("c")
    draws: list[int] = []

    def draw(n: int) -> int:
        draws.append(n)
        return n - 1

    chosen, candidates = balanced_choice([a, b, c], {"a": 2, "b": 1, "c": 1}, draw)
    assert (chosen, candidates, draws) == (c, [b, c], [2])
