"""Who earns a bonus under a rule: ranks with ties, thresholds, and who does not compete."""

from __future__ import annotations

from decimal import Decimal

import pytest

from kermitbot.study.bonuses import BonusRule, BonusRuleError, Trainer, earners, rule_of


def rank(share: float) -> BonusRule:
    return BonusRule("rank", Decimal("1.00"), share=share)


def trainers(*goals: int, ineligible: tuple[int, ...] = ()) -> list[Trainer]:
    return [Trainer(i, g, i not in ineligible) for i, g in enumerate(goals)]


def test_the_best_share_earns_it() -> None:
    # 25 % of 8 is 2 places: the two with the most goals
    assert earners(rank(0.25), trainers(3, 9, 1, 7, 2, 5, 4, 6)) == {1, 3}
    # 10 % of 30 is 3 places, not 4 (0.1 × 30 is 3.0000000000000004 in binary)
    assert len(earners(rank(0.1), trainers(*range(1, 31)))) == 3
    # a share of fewer than one trainer still rewards the best one
    assert earners(rank(0.25), trainers(2, 8, 5)) == {1}


def test_everyone_tied_with_the_last_place_earns_it() -> None:
    # two places; the second has 4 goals, as two others do: all three earn it
    assert earners(rank(0.25), trainers(9, 4, 4, 4, 1, 0, 2, 3)) == {0, 1, 2, 3}


def test_trainers_the_analysis_excludes_neither_earn_nor_count() -> None:
    # the two excluded have the most goals; of the four left, half is two places
    assert earners(rank(0.5), trainers(20, 3, 19, 8, 5, 1, ineligible=(0, 2))) == {3, 4}
    assert earners(rank(0.5), trainers(5, 6, ineligible=(0, 1))) == set()


def test_a_robot_that_never_found_the_water_earns_no_rank_bonus() -> None:
    assert earners(rank(0.5), trainers(0, 0, 0, 0)) == set()
    assert earners(rank(0.75), trainers(2, 0, 0, 0)) == {0}


def test_a_threshold_pays_everyone_who_reaches_it() -> None:
    rule = BonusRule("threshold", Decimal("0.50"), "USD", goals=5)
    assert earners(rule, trainers(5, 4, 12, 0, 5, ineligible=(4,))) == {0, 2}


@pytest.mark.parametrize(
    ("fields", "message"),
    [
        (("rank", "1.00", "GBP", "0", ""), "share"),
        (("rank", "1.00", "GBP", "120", ""), "share"),
        (("rank", "-1", "GBP", "25", ""), "positive"),
        (("rank", "1.005", "GBP", "25", ""), "two decimals"),
        (("rank", "one", "GBP", "25", ""), "not an amount"),
        (("rank", "1.00", "XYZ", "25", ""), "currency"),
        (("threshold", "1.00", "GBP", "", "0"), "at least one goal"),
        (("threshold", "1.00", "GBP", "", "many"), "not a number"),
        (("lottery", "1.00", "GBP", "", ""), "rank or by threshold"),
    ],
)
def test_a_mistaken_rule_is_refused_with_the_reason(
    fields: tuple[str, str, str, str, str], message: str
) -> None:
    with pytest.raises(BonusRuleError, match=message):
        BonusRule.of(*fields)


def test_a_rule_is_kept_in_the_settings_and_versioned() -> None:
    rule = BonusRule.of("rank", "1.50", "GBP", "25")
    assert rule.share == 0.25 and rule.amount == Decimal("1.50")
    assert rule_of({"bonus": rule.to_dict()}) == rule
    assert rule_of({}) is None
    assert rule.version != BonusRule.of("rank", "1.50", "GBP", "30").version
    assert rule.version == BonusRule.of("rank", "1.5", "GBP", "25.0").version
