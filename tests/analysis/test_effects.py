"""Effect sizes and their intervals against published values and independent references."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from scipy import stats
from scipy.stats.contingency import odds_ratio

from analysis.effects import (
    binomial_interval,
    conditional_odds_ratio,
    probability_of_superiority,
    rank_biserial,
    rate_difference,
    spearman_interval,
    wilson,
)


@pytest.mark.parametrize(
    ("hits", "n", "low", "high"),
    [
        # Newcombe (1998), "Interval estimation for the difference between independent
        # proportions", Table II, method 10
        ((56, 48), (70, 80), 0.0524, 0.3339),
        ((9, 3), (10, 10), 0.1705, 0.8090),
        ((5, 0), (56, 29), -0.0381, 0.1926),
    ],
)
def test_rate_difference_interval_is_newcombes_hybrid_score(
    hits: tuple[int, int], n: tuple[int, int], low: float, high: float
) -> None:
    e = rate_difference(hits, n)
    assert e.value == pytest.approx(hits[0] / n[0] - hits[1] / n[1])
    assert (round(e.low, 4), round(e.high, 4)) == (low, high)


def test_wilson_interval_matches_newcombes_example() -> None:
    low, high = wilson(81, 263)  # Newcombe (1998), single proportion: 0.2553 to 0.3662
    assert (round(low, 4), round(high, 4)) == (0.2553, 0.3662)


def test_conditional_odds_ratio_equals_scipy_on_every_small_table() -> None:
    for n1, n2 in ((4, 4), (7, 11), (3, 20)):
        for a, c in itertools.product(range(n1 + 1), range(n2 + 1)):
            mine = conditional_odds_ratio((a, c), (n1, n2))
            reference = odds_ratio([[a, n1 - a], [c, n2 - c]], kind="conditional")
            interval = reference.confidence_interval(0.95)
            for got, expected in (
                (mine.value, reference.statistic),
                (mine.low, interval.low),
                (mine.high, interval.high),
            ):
                if math.isnan(expected) or math.isinf(expected) or expected == 0:
                    assert got == expected or (math.isnan(got) and math.isnan(expected))
                else:
                    assert got == pytest.approx(expected, rel=1e-7)


def test_conditional_odds_ratio_of_the_tea_tasting_table_by_hand() -> None:
    """Margins 4, 4 and 4 hits: P(X = x) ∝ C(4, x) C(4, 4 − x) ψˣ = (1, 16, 36, 16, 1) ψˣ, and
    E[X] = 3 reduces to ψ⁴ − 36ψ² − 32ψ − 3 = 0 (R's fisher.test prints 6.408309)."""
    roots = np.roots([1, 0, -36, -32, -3])
    mle = max(r.real for r in roots if abs(r.imag) < 1e-12)
    assert conditional_odds_ratio((3, 1), (4, 4)).value == pytest.approx(mle, rel=1e-9)
    assert mle == pytest.approx(6.408309, abs=2e-5)


def enumerated_superiority(x: list[float], y: list[float]) -> float:
    wins = sum((a > b) + 0.5 * (a == b) for a in x for b in y)
    return wins / (len(x) * len(y))


def test_probability_of_superiority_is_u_over_the_pairs() -> None:
    rng = np.random.default_rng(4)
    x, y = list(rng.integers(0, 6, 9).astype(float)), list(rng.integers(0, 6, 12).astype(float))
    u = stats.mannwhitneyu(x, y, method="asymptotic").statistic
    e = probability_of_superiority(u, (9, 12))
    assert e.value == pytest.approx(enumerated_superiority(x, y))
    assert e.low < e.value < e.high
    r = rank_biserial(e)
    assert (r.value, r.low, r.high) == pytest.approx(
        (2 * e.value - 1, 2 * e.low - 1, 2 * e.high - 1)
    )


def test_superiority_interval_is_symmetric_and_stays_inside_zero_one() -> None:
    half = probability_of_superiority(50.0, (10, 10))
    assert half.low + half.high == pytest.approx(1.0)
    separated = probability_of_superiority(100.0, (10, 10))  # every A above every B
    assert separated.high == 1.0 and 0.5 < separated.low < 1.0
    none = probability_of_superiority(0.0, (10, 10))
    assert none.low == 0.0 and none.high == pytest.approx(1 - separated.low)


def test_superiority_interval_covers_the_true_value_about_95_percent_of_the_time() -> None:
    rng = np.random.default_rng(11)
    shift, n = 0.8, 15
    truth = stats.norm.cdf(shift / math.sqrt(2))  # P(A > B) for A ~ N(shift, 1), B ~ N(0, 1)
    covered = 0
    trials = 600
    for _ in range(trials):
        x, y = rng.normal(shift, 1, n), rng.normal(0, 1, n)
        u = stats.mannwhitneyu(x, y, method="asymptotic").statistic
        e = probability_of_superiority(u, (n, n))
        covered += e.low <= truth <= e.high
    assert 0.92 <= covered / trials <= 0.98


def test_spearman_interval_by_hand() -> None:
    # z = atanh(0.5) = 0.549306; s.e. = sqrt(1.06 / 17) = 0.249706; 1.959964 × s.e. = 0.489415
    e = spearman_interval(0.5, 20)
    assert e.low == pytest.approx(math.tanh(0.549306 - 0.489415), abs=1e-5)
    assert e.high == pytest.approx(math.tanh(0.549306 + 0.489415), abs=1e-5)
    assert (round(e.low, 4), round(e.high, 4)) == (0.0598, 0.7774)


def test_clopper_pearson_is_the_beta_quantiles() -> None:
    low, high = binomial_interval(3, 10)
    assert low == pytest.approx(stats.beta.ppf(0.025, 3, 8))
    assert high == pytest.approx(stats.beta.ppf(0.975, 4, 7))
    assert binomial_interval(0, 10)[0] == 0.0 and binomial_interval(10, 10)[1] == 1.0
