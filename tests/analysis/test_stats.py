"""Each statistic against an independent computation."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from analysis.stats import TestResult as Result
from analysis.stats import fisher_exact, holm, mann_whitney, spearman
from tests.analysis.by_hand import fisher_by_hand


@pytest.mark.parametrize(
    ("a", "n1", "c", "n2"), [(10, 10, 1, 7), (3, 9, 7, 8), (0, 5, 0, 6), (4, 12, 9, 13)]
)
def test_fisher_matches_the_hypergeometric_by_hand(a: int, n1: int, c: int, n2: int) -> None:
    result = fisher_exact("Fisher Success (5)", ("x", "y"), (a, c), (n1, n2))
    assert result.p_value == pytest.approx(fisher_by_hand(a, n1, c, n2), rel=1e-9)


def test_fisher_reproduces_the_p_values_reported_in_001() -> None:
    # 001's success bars after filtering: γ=0 10 of 10, γ=0.7 7 of 8, γ=0.9 5 of 10, γ=1 1 of 7
    # (the only counts consistent with all three reported p-values at these sample sizes)
    def p(a: tuple[int, int], b: tuple[int, int]) -> float:
        result = fisher_exact("Fisher Success (5)", ("γ=0", "other"), (a[0], b[0]), (a[1], b[1]))
        assert result.p_value is not None
        return round(result.p_value, 4)

    assert p((10, 10), (1, 7)) == 0.0006
    assert p((10, 10), (5, 10)) == 0.0325
    assert p((10, 10), (7, 8)) == 0.4444


def test_fisher_direction_and_empty_groups() -> None:
    assert fisher_exact("F", ("a", "b"), (9, 2), (10, 10)).better == "a"
    assert fisher_exact("F", ("a", "b"), (9, 2), (10, 10), higher_is_better=False).better == "b"
    empty = fisher_exact("F", ("a", "b"), (0, 2), (0, 10))
    assert empty.p_value is None and empty.note and "empty" in empty.note


def exact_mwu_by_enumeration(x: list[float], y: list[float]) -> float:
    values = x + y
    observed = sum((a > b) + 0.5 * (a == b) for a in x for b in y)
    us = []
    for chosen in itertools.combinations(range(len(values)), len(x)):
        xs = [values[i] for i in chosen]
        ys = [values[i] for i in range(len(values)) if i not in chosen]
        us.append(sum((a > b) + 0.5 * (a == b) for a in xs for b in ys))
    us_array = np.array(us)
    low, high = np.mean(us_array <= observed), np.mean(us_array >= observed)
    return min(1.0, 2.0 * float(min(low, high)))


def test_exact_mann_whitney_matches_enumeration_on_small_samples() -> None:
    x, y = [3.0, 8.0, 12.0, 20.0, 41.0], [1.0, 2.0, 5.0, 6.0, 7.0, 9.0]
    result = mann_whitney("MWU Episodes Finished", ("x", "y"), x, y, higher_is_better=True)
    assert "exact" in result.method
    assert result.p_value == pytest.approx(exact_mwu_by_enumeration(x, y), rel=1e-9)
    assert result.statistic == sum(a > b for a in x for b in y)
    assert result.better == "x"


def test_the_better_condition_has_the_better_mean_rank_not_the_better_median() -> None:
    # x's median (10) is above y's (5), but y's mean rank (5.6) is above x's (5.4): by hand,
    # the pooled order is x x y y y y x x x y
    x, y = [1.0, 2.0, 10.0, 11.0, 12.0], [3.0, 4.0, 5.0, 6.0, 13.0]
    higher = mann_whitney("MWU Episodes Finished", ("x", "y"), x, y, higher_is_better=True)
    assert higher.details["mean_ranks"] == [5.4, 5.6]
    assert higher.better == "y"
    lower = mann_whitney("MWU Time To Goal", ("x", "y"), x, y, higher_is_better=False)
    assert lower.better == "x"


def test_mann_whitney_with_ties_uses_the_corrected_normal_approximation() -> None:
    x, y = [1.0, 2.0, 2.0, 3.0, 5.0, 5.0], [0.0, 0.0, 1.0, 1.0, 2.0]
    result = mann_whitney("MWU Time To Goal", ("x", "y"), x, y, higher_is_better=False)
    assert "tie correction" in result.method and "continuity" in result.method
    # by hand: U, its mean, the tie-corrected variance and the continuity correction
    n1, n2 = len(x), len(y)
    ranks = __import__("scipy.stats", fromlist=["rankdata"]).rankdata(x + y)
    u = ranks[:n1].sum() - n1 * (n1 + 1) / 2
    _, counts = np.unique(x + y, return_counts=True)
    n = n1 + n2
    variance = n1 * n2 / 12 * ((n + 1) - (counts**3 - counts).sum() / (n * (n - 1)))
    z = (abs(u - n1 * n2 / 2) - 0.5) / math.sqrt(variance)
    expected = math.erfc(z / math.sqrt(2))
    assert result.p_value == pytest.approx(expected, rel=1e-9)
    assert result.better == "y"  # lower time to goal is better


def test_spearman_with_ties_is_pearson_on_average_ranks() -> None:
    x = [1.0, 2.0, 2.0, 4.0, 5.0, math.inf, 3.0]
    y = [0.0, 1.0, 1.0, 2.0, 2.0, 2.0, 0.0]
    result = spearman("Spearman Success (c)", ["c"], x, y)
    rx = [1, 2.5, 2.5, 5, 6, 7, 4]  # inf ranks highest
    ry = [1.5, 3.5, 3.5, 6, 6, 6, 1.5]
    rho = float(np.corrcoef(rx, ry)[0, 1])
    t = rho * math.sqrt(5 / (1 - rho**2))
    from scipy import stats

    assert result.statistic == pytest.approx(rho, rel=1e-12)
    assert result.p_value == pytest.approx(2 * stats.t.sf(abs(t), 5), rel=1e-9)
    assert result.better == "positive"


def test_too_small_samples_say_so() -> None:
    assert spearman("S", ["c"], [1.0, 2.0], [1.0, 2.0]).note == "not computed: fewer than 4 pairs"
    assert mann_whitney("M", ("a", "b"), [1.0], [2.0, 3.0], True).p_value is None
    constant = spearman("S", ["c"], [1.0, 2.0, 3.0, 4.0], [2.0, 2.0, 2.0, 2.0])
    assert constant.p_value is None and "constant" in (constant.note or "")
    nan_pairs = spearman("S", ["c"], [1.0, math.nan, 3.0, 4.0, 5.0], [1.0, 2.0, 3.0, 4.0, 5.0])
    assert nan_pairs.n == [4]


def p_test(name: str, p: float | None, family: str = "") -> Result:
    return Result(name, ["a", "b"], [5, 5], None, p, "m", family=family)


def test_holm_adjusts_within_each_family_by_hand() -> None:
    """p = 0.01, 0.04, 0.03, 0.005 in one family: sorted 0.005 × 4 = 0.02, 0.01 × 3 = 0.03,
    0.03 × 2 = 0.06, 0.04 × 1 = 0.04 → kept monotone: 0.06."""
    family = [p_test("F", p) for p in (0.01, 0.04, 0.03, 0.005)]
    alone = p_test("G", 0.02)
    missing = p_test("F", None)
    holm([*family, alone, missing])
    assert [t.p_holm for t in family] == pytest.approx([0.03, 0.06, 0.06, 0.02])
    assert alone.p_holm == pytest.approx(0.02)  # a family of one is not adjusted
    assert missing.p_holm is None
    big = [p_test("H", 0.6), p_test("H", 0.7)]
    holm(big)  # 0.6 × 2 = 1.2 → 1; 0.7 × 1 = 0.7 → kept monotone: 1
    assert [t.p_holm for t in big] == [1.0, 1.0]


def test_families_group_a_named_test_over_its_pairs() -> None:
    a, b = (
        p_test("Spearman Success (x)", 0.01, "Spearman Success"),
        p_test("Spearman Success (y)", 0.02, "Spearman Success"),
    )
    holm([a, b])
    assert (a.p_holm, b.p_holm) == pytest.approx((0.02, 0.02))
