"""The papers' named tests, each reporting its statistic, p-value, sample sizes, direction and
the exact method used. A test whose samples are too small says so instead of a number."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
from scipy import stats

from analysis.effects import (
    Estimate,
    conditional_odds_ratio,
    probability_of_superiority,
    rank_biserial,
    rate_difference,
    spearman_interval,
)

MIN_SPEARMAN_N = 4
MWU_EXACT_MAX_N = 20


@dataclass
class TestResult:
    name: str
    groups: list[str]
    n: list[int]
    statistic: float | None
    p_value: float | None
    method: str
    better: str | None = None
    note: str | None = None
    details: dict[str, Any] = field(default_factory=dict)
    statistic_name: str = ""
    """What ``statistic`` is: "odds ratio" (the sample's), "U" (of the first group) or "ρ"."""
    effects: dict[str, Estimate] = field(default_factory=dict)
    """Effect sizes with 95 % intervals (``analysis.effects``), by name."""
    family: str = ""
    """The tests corrected together for multiple comparisons (``holm``); defaults to the
    name: one named test over every pair of conditions."""
    p_holm: float | None = None

    def __post_init__(self) -> None:
        self.family = self.family or self.name

    def to_dict(self) -> dict[str, Any]:
        data = asdict(self)
        for key in ("statistic", "p_value"):
            value = data[key]
            if value is not None and not math.isfinite(value):
                data[key] = None
        return data


def holm(tests: list[TestResult]) -> None:
    """Holm's step-down adjustment within each family, in place; tests without a p-value
    neither count towards a family's size nor get an adjusted value."""
    families: dict[str, list[TestResult]] = {}
    for t in tests:
        if t.p_value is not None:
            families.setdefault(t.family, []).append(t)
    for members in families.values():
        ordered = sorted(members, key=lambda t: t.p_value or 0.0)
        running = 0.0
        for i, t in enumerate(ordered):
            running = max(running, min(1.0, (len(ordered) - i) * (t.p_value or 0.0)))
            t.p_holm = running


def not_computed(
    name: str, groups: list[str], n: list[int], method: str, why: str, family: str = ""
) -> TestResult:
    return TestResult(
        name, groups, n, None, None, method, note=f"not computed: {why}", family=family
    )


def fisher_exact(
    name: str,
    groups: tuple[str, str],
    hits: tuple[int, int],
    n: tuple[int, int],
    higher_is_better: bool = True,
    effects: bool = True,
) -> TestResult:
    """Two-sided Fisher's exact test on a 2×2 table (hits vs misses by group), with the
    difference in rates and the odds ratio (``effects``: skipped by the power analysis,
    which needs only p)."""
    method = "Fisher's exact test, two-sided (sum of tables as or less probable)"
    if min(n) == 0:
        return not_computed(name, list(groups), list(n), method, "a group is empty")
    table = [[hits[0], n[0] - hits[0]], [hits[1], n[1] - hits[1]]]
    odds, p = stats.fisher_exact(table, alternative="two-sided")
    rates = (hits[0] / n[0], hits[1] / n[1])
    better = (
        None if rates[0] == rates[1] else groups[int((rates[1] > rates[0]) == higher_is_better)]
    )
    return TestResult(
        name, list(groups), list(n), float(odds), float(p), method, better,
        details={"hits": list(hits), "rates": list(rates)}, statistic_name="odds ratio",
        effects={
            "rate_difference": rate_difference(hits, n),
            "odds_ratio": conditional_odds_ratio(hits, n),
        } if effects else {},
    )  # fmt: skip


def mann_whitney(
    name: str,
    groups: tuple[str, str],
    x: list[float],
    y: list[float],
    higher_is_better: bool,
    effects: bool = True,
) -> TestResult:
    """Two-sided Mann–Whitney U; exact distribution when there are no ties and both samples
    have at most 20 values, else the normal approximation with tie and continuity corrections."""
    n = [len(x), len(y)]
    if min(n) < 2:
        return not_computed(
            name, list(groups), n, "Mann–Whitney U", "fewer than 2 values in a group"
        )
    values = np.concatenate([x, y])
    ties = len(np.unique(values)) < len(values)
    if np.all(values == values[0]):
        return not_computed(name, list(groups), n, "Mann–Whitney U", "all values are equal")
    exact = not ties and max(n) <= MWU_EXACT_MAX_N
    method = "Mann–Whitney U, two-sided, " + (
        "exact distribution (no ties)"
        if exact
        else "normal approximation with tie correction and continuity correction"
    )
    result = stats.mannwhitneyu(
        x,
        y,
        alternative="two-sided",
        method="exact" if exact else "asymptotic",
        use_continuity=True,
    )
    means = (float(np.mean(x)), float(np.mean(y)))
    medians = (float(np.median(x)), float(np.median(y)))
    ranks = stats.rankdata(values)
    mean_ranks = (float(np.mean(ranks[: n[0]])), float(np.mean(ranks[n[0] :])))
    # 000 (Figure 13): the better condition has the better mean rank, the test's own scale
    first_higher = None if mean_ranks[0] == mean_ranks[1] else mean_ranks[0] > mean_ranks[1]
    better = None if first_higher is None else groups[0 if first_higher == higher_is_better else 1]
    superiority = (
        probability_of_superiority(float(result.statistic), (n[0], n[1])) if effects else None
    )
    return TestResult(
        name, list(groups), n, float(result.statistic), float(result.pvalue), method, better,
        details={
            "means": list(means), "medians": list(medians), "mean_ranks": list(mean_ranks),
            "U_of": groups[0],
        },
        statistic_name="U", effects={
            "probability_of_superiority": superiority, "rank_biserial": rank_biserial(superiority)
        } if superiority else {},
    )  # fmt: skip


def spearman(
    name: str, groups: list[str], x: list[float], y: list[float], family: str = ""
) -> TestResult:
    """Spearman's ρ with average ranks for ties (infinite values rank highest); p-value from
    the t distribution with n − 2 degrees of freedom, two-sided."""
    method = "Spearman rank correlation, average ranks for ties, two-sided t-approximation"
    pairs = [(a, b) for a, b in zip(x, y, strict=True) if not (math.isnan(a) or math.isnan(b))]
    n = len(pairs)
    if n < MIN_SPEARMAN_N:
        return not_computed(name, groups, [n], method, f"fewer than {MIN_SPEARMAN_N} pairs", family)
    a = np.array([p[0] for p in pairs])
    b = np.array([p[1] for p in pairs])
    if np.all(a == a[0]) or np.all(b == b[0]):
        return not_computed(name, groups, [n], method, "one variable is constant", family)
    ra, rb = stats.rankdata(a), stats.rankdata(b)
    rho = float(np.corrcoef(ra, rb)[0, 1])
    if abs(rho) >= 1.0:
        p = 0.0
    else:
        t = rho * math.sqrt((n - 2) / (1 - rho**2))
        p = float(2 * stats.t.sf(abs(t), n - 2))
    direction = "positive" if rho > 0 else "negative" if rho < 0 else None
    return TestResult(
        name, groups, [n], rho, p, method, direction, statistic_name="ρ",
        effects={"rho": spearman_interval(rho, n)}, family=family,
    )  # fmt: skip
