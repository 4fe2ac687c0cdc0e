"""Power by simulation against power computed exactly."""

from __future__ import annotations

import math

import numpy as np
import pytest

from analysis.metrics import ParticipantMetrics
from analysis.power import fisher_power, power_curve
from tests.analysis.by_hand import fisher_by_hand


def power_by_hand(p1: float, p2: float, n1: int, n2: int, alpha: float) -> float:
    """Every pair of success counts, weighted by two binomials, rejected or not by the
    hypergeometric Fisher test written out by hand."""
    total = 0.0
    for a in range(n1 + 1):
        for c in range(n2 + 1):
            weight = (
                math.comb(n1, a) * p1**a * (1 - p1) ** (n1 - a)
                * math.comb(n2, c) * p2**c * (1 - p2) ** (n2 - c)
            )  # fmt: skip
            if fisher_by_hand(a, n1, c, n2) < alpha:
                total += weight
    return total


@pytest.mark.parametrize(("p1", "p2", "n1", "n2"), [(0.2, 0.8, 6, 7), (0.5, 0.9, 10, 10)])
def test_exact_fisher_power_equals_the_enumeration_by_hand(
    p1: float, p2: float, n1: int, n2: int
) -> None:
    assert fisher_power(p1, p2, n1, n2) == pytest.approx(power_by_hand(p1, p2, n1, n2, 0.05))


def test_fisher_power_is_at_most_alpha_when_the_rates_are_equal() -> None:
    # Fisher's test is conservative: its size never exceeds α
    for n in (5, 12, 25):
        assert fisher_power(0.4, 0.4, n, n) <= 0.05


def pool(successes: int, size: int) -> list[ParticipantMetrics]:
    return [
        ParticipantMetrics(
            participant_id=i,
            condition="x",
            algorithm="vi",
            gamma=0.99,
            episodic=False,
            simulated=True,
            success="full" if i < successes else "none",
            episodes_finished=10 if i < successes else 0,
        )
        for i in range(size)
    ]


def test_simulated_fisher_power_agrees_with_the_exact_power() -> None:
    """Pools with success rates 0.3 and 0.8: studies drawn from them are two binomials, so
    the simulated power must match the exact computation within its Monte Carlo error."""
    curve = power_curve(
        "fisher-success",
        ("a", "b"),
        (pool(300, 1000), pool(800, 1000)),
        [8, 16, 24],
        studies=3000,
        seed=4,
        pool_replicates=2,
    )
    for point in curve.points:
        exact = fisher_power(0.3, 0.8, point.n, point.n)
        assert point.exact == pytest.approx(exact)
        assert abs(point.power - exact) < 3.5 * math.sqrt(exact * (1 - exact) / 3000)
    assert curve.pool_success == (0.3, 0.8)
    powers = [p.power for p in curve.points]
    assert powers == sorted(powers)  # power grows with N
    required = curve.required
    assert required is not None and fisher_power(0.3, 0.8, required, required) >= 0.75


def test_a_pool_without_analysed_trainers_is_an_error() -> None:
    with pytest.raises(ValueError, match="excluded"):
        power_curve("fisher-success", ("a", "b"), ([], pool(1, 2)), [5])


def test_mann_whitney_power_is_alpha_sized_for_identical_pools() -> None:
    rng = np.random.default_rng(2)
    same = pool(0, 400)
    for m, value in zip(same, rng.integers(0, 11, len(same)), strict=True):
        m.episodes_finished = int(value)
    curve = power_curve(
        "mwu-episodes-finished", ("a", "b"), (same, same), [20], studies=1000, seed=1,
        pool_replicates=1,
    )  # fmt: skip
    assert curve.points[0].power == pytest.approx(0.05, abs=0.025)
    assert curve.points[0].exact is None
