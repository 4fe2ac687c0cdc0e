"""Performance bonuses: an experiment's optional rule for paying its better trainers more,
and who earns one under it.

A rule is one of

- **rank**: the best ``share`` of each condition's trainers earn ``amount``, ranked by the
  experiment's success measure (the analysis' goals in its window, ``analysis.metrics``);
- **threshold**: every trainer whose robot reached the water at least ``goals`` times in
  that window earns ``amount``.

Decided here, and told to participants and experimenters alike (``docs/bonuses.md``):

- **Who competes.** Only participants the analysis keeps: simulated participants never earn
  a bonus, nor do repeat participations, incomplete runs or non-compliant trainers (fewer
  than 2 presses per 100 steps): the same rule that keeps them out of the results keeps them
  out of the bonus, so that pressing nothing cannot pay. They do not count in the ranking.
- **Ties.** Everyone tied with the last trainer inside the share earns it (the share is a
  floor, never a reason to split equal trainers); a trainer whose robot never reached the
  water earns no rank bonus.
- **Changes.** The rule is fixed once a participant has consented: what they were told is
  what they are paid by. Every bonus records the rule's version.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass
from decimal import Decimal, InvalidOperation
from typing import Any, Literal

CURRENCIES = ("GBP", "USD", "EUR")
BonusKind = Literal["rank", "threshold"]


class BonusRuleError(ValueError):
    """A rule that cannot be used (the message says why)."""


@dataclass(frozen=True)
class BonusRule:
    kind: BonusKind
    amount: Decimal
    """What each earning trainer is paid, in ``currency`` (two decimals at most)."""
    currency: str = "GBP"
    share: float | None = None
    """rank: the share of each condition's trainers who earn it (0 < share ≤ 1)."""
    goals: int | None = None
    """threshold: goals within the analysis window needed to earn it."""

    def __post_init__(self) -> None:
        if self.kind not in ("rank", "threshold"):
            raise BonusRuleError(f"a bonus is by rank or by threshold, not {self.kind!r}")
        if self.currency not in CURRENCIES:
            raise BonusRuleError(f"currency must be one of {', '.join(CURRENCIES)}")
        if not self.amount.is_finite() or self.amount <= 0:
            raise BonusRuleError("the bonus must be a positive amount")
        cents = self.amount.quantize(Decimal("0.01"))
        if self.amount != cents:
            raise BonusRuleError("the bonus has at most two decimals")
        object.__setattr__(self, "amount", cents)  # 1.5 is 1.50: one rule, one version
        if self.kind == "rank" and (self.share is None or not 0 < self.share <= 1):
            raise BonusRuleError("a rank bonus needs a share of trainers above 0 and at most 1")
        if self.kind == "threshold" and (self.goals is None or self.goals < 1):
            raise BonusRuleError("a threshold bonus needs at least one goal")

    @classmethod
    def of(
        cls, kind: str, amount: str, currency: str, share: str = "", goals: str = ""
    ) -> BonusRule:
        """A rule from a form's text fields (a share given in percent)."""
        if kind not in ("rank", "threshold"):
            raise BonusRuleError(f"a bonus is by rank or by threshold, not {kind!r}")
        try:
            money = Decimal(amount.strip())
        except InvalidOperation:
            raise BonusRuleError(f"not an amount: {amount!r}") from None
        try:
            if kind == "rank":
                return cls("rank", money, currency, share=float(share) / 100)
            return cls("threshold", money, currency, goals=int(goals))
        except ValueError as error:
            if isinstance(error, BonusRuleError):
                raise
            raise BonusRuleError(f"not a number: {error}") from None

    def to_dict(self) -> dict[str, Any]:
        data: dict[str, Any] = {
            "kind": self.kind,
            "amount": str(self.amount),
            "currency": self.currency,
        }
        if self.kind == "rank":
            data["share"] = self.share
        else:
            data["goals"] = self.goals
        return data

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> BonusRule:
        return cls(
            data["kind"],
            Decimal(data["amount"]),
            data.get("currency", "GBP"),
            share=data.get("share"),
            goals=data.get("goals"),
        )

    @property
    def version(self) -> str:
        """A short digest of the rule, stored with every bonus paid by it."""
        text = json.dumps(self.to_dict(), sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:12]


def rule_of(settings: dict[str, Any]) -> BonusRule | None:
    """The experiment's rule, if it has one (kept in its settings as ``bonus``)."""
    data = settings.get("bonus")
    return None if data is None else BonusRule.from_dict(data)


@dataclass(frozen=True)
class Trainer:
    """One participant of a condition as the bonus sees them."""

    participant_id: int
    goals: int
    """Goals within the analysis window."""
    eligible: bool
    """Kept by the analysis (not simulated, first participation, complete, compliant)."""


def earners(rule: BonusRule, trainers: list[Trainer]) -> set[int]:
    """The participants of one condition who earn ``rule``'s bonus."""
    eligible = [t for t in trainers if t.eligible]
    if rule.kind == "threshold":
        assert rule.goals is not None
        return {t.participant_id for t in eligible if t.goals >= rule.goals}
    assert rule.share is not None
    if not eligible:
        return set()
    places = math.ceil(rule.share * len(eligible) - 1e-9)  # 25 % of 8 is 2, not 3
    ranked = sorted((t.goals for t in eligible), reverse=True)
    cutoff = ranked[max(places, 1) - 1]
    return {t.participant_id for t in eligible if t.goals >= cutoff and t.goals > 0}
