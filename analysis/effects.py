"""Effect sizes with 95 % confidence intervals, to set beside each test's p-value.

Methods (each named in the result it produces):

* **Difference in rates** p₁ − p₂: Newcombe's hybrid score interval (1998, method 10), built
  from the two Wilson score intervals; it stays inside [−1, 1] and behaves at 0 and n.
* **Odds ratio**: the conditional maximum-likelihood estimate with the exact interval that
  inverts Fisher's test (as R's ``fisher.test`` reports it).
* **Probability of superiority** θ = P(A > B) + ½ P(A = B) = U_A / (n_A n_B), with
  Newcombe's (2006, method 5) score interval from the Hanley–McNeil variance; the
  rank-biserial correlation is 2θ − 1 with the interval mapped the same way.
* **Spearman's ρ**: Fisher's z with the Fieller–Hartley–Pearson (1957) standard error
  √(1.06 / (n − 3)).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import optimize, special, stats

CONFIDENCE = 0.95
Z = float(stats.norm.ppf(0.5 + CONFIDENCE / 2))
EDGE = 1e-12


@dataclass(frozen=True)
class Estimate:
    value: float
    low: float
    high: float
    method: str

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def wilson(hits: int, n: int) -> tuple[float, float]:
    """Wilson's score interval for a proportion."""
    p = hits / n
    centre = (p + Z**2 / (2 * n)) / (1 + Z**2 / n)
    half = Z * math.sqrt(p * (1 - p) / n + Z**2 / (4 * n**2)) / (1 + Z**2 / n)
    return max(0.0, centre - half), min(1.0, centre + half)


def rate_difference(hits: tuple[int, int], n: tuple[int, int]) -> Estimate:
    p1, p2 = hits[0] / n[0], hits[1] / n[1]
    l1, u1 = wilson(hits[0], n[0])
    l2, u2 = wilson(hits[1], n[1])
    d = p1 - p2
    return Estimate(
        d,
        d - math.sqrt((p1 - l1) ** 2 + (u2 - p2) ** 2),
        d + math.sqrt((u1 - p1) ** 2 + (p2 - l2) ** 2),
        "Newcombe hybrid score interval (method 10)",
    )


@dataclass(frozen=True)
class NoncentralHypergeometric:
    """The conditional distribution of the first group's hits in a 2×2 table with fixed
    margins (Fisher's), for odds ratio ψ: P(X = x) ∝ C(n₁, x) C(n₂, t − x) ψˣ."""

    support: NDArray[np.float64]
    log_weights: NDArray[np.float64]

    @classmethod
    def of(cls, hits: tuple[int, int], n: tuple[int, int]) -> NoncentralHypergeometric:
        total = hits[0] + hits[1]
        x = np.arange(max(0, total - n[1]), min(n[0], total) + 1, dtype=np.float64)
        log_weights = (
            special.gammaln(n[0] + 1) - special.gammaln(x + 1) - special.gammaln(n[0] - x + 1)
            + special.gammaln(n[1] + 1) - special.gammaln(total - x + 1)
            - special.gammaln(n[1] - total + x + 1)
        )  # fmt: skip
        return cls(x, log_weights)

    def pmf(self, log_psi: float) -> NDArray[np.float64]:
        logs = self.log_weights + self.support * log_psi
        p: NDArray[np.float64] = np.exp(logs - special.logsumexp(logs))
        return p

    def mean(self, log_psi: float) -> float:
        return float(self.pmf(log_psi) @ self.support)

    def at_least(self, x: int, log_psi: float) -> float:
        return float(self.pmf(log_psi)[self.support >= x].sum())

    def at_most(self, x: int, log_psi: float) -> float:
        return float(self.pmf(log_psi)[self.support <= x].sum())


LOG_PSI_BOUND = 100.0
"""Root searches for log ψ stay within ±100 (ψ between e⁻¹⁰⁰ and e¹⁰⁰)."""


def conditional_odds_ratio(hits: tuple[int, int], n: tuple[int, int]) -> Estimate:
    """The conditional MLE (E[X; ψ] = x) and the exact interval: ψ_low with
    P(X ≥ x; ψ_low) = α/2 and ψ_high with P(X ≤ x; ψ_high) = α/2 (0 and ∞ at the ends of
    the support), as R's ``fisher.test`` and SciPy's ``odds_ratio(kind="conditional")``."""
    method = "conditional MLE, exact interval inverting Fisher's test"
    dist = NoncentralHypergeometric.of(hits, n)
    x = hits[0]
    low_end, high_end = int(dist.support[0]), int(dist.support[-1])
    if low_end == high_end:
        return Estimate(math.nan, 0.0, math.inf, method)
    alpha = 1 - CONFIDENCE

    def root(f: Callable[[float], float]) -> float:
        return math.exp(optimize.brentq(f, -LOG_PSI_BOUND, LOG_PSI_BOUND, xtol=1e-12))

    if x == low_end:
        value = 0.0
    elif x == high_end:
        value = math.inf
    else:
        value = root(lambda t: dist.mean(t) - x)
    low = 0.0 if x == low_end else root(lambda t: dist.at_least(x, t) - alpha / 2)
    high = math.inf if x == high_end else root(lambda t: dist.at_most(x, t) - alpha / 2)
    return Estimate(value, low, high, method)


def superiority_variance(theta: float, n: tuple[int, int]) -> float:
    """Hanley–McNeil variance of θ̂ with Newcombe's (2006) substitution Q₁ = θ/(2 − θ),
    Q₂ = 2θ²/(1 + θ) and the mean sample size for both groups."""
    half = (n[0] + n[1]) / 2
    return (
        theta
        * (1 - theta)
        * (1 + (half - 1) * (1 - theta) / (2 - theta) + (half - 1) * theta / (1 + theta))
        / (n[0] * n[1])
    )


def probability_of_superiority(u_first: float, n: tuple[int, int]) -> Estimate:
    """θ of the first group over the second, from its Mann–Whitney U."""
    theta = u_first / (n[0] * n[1])

    def gap(t: float) -> float:
        return (theta - t) ** 2 - Z**2 * superiority_variance(t, n)

    # gap is θ̂² at 0 and (1 − θ̂)² at 1, and negative at θ̂ (just inside (0, 1) when θ̂ is
    # 0 or 1, where the variance outgrows the squared distance): one root on each side
    inside = min(max(theta, EDGE), 1 - EDGE)
    low = 0.0 if theta <= 0 else float(optimize.brentq(gap, 0.0, inside))
    high = 1.0 if theta >= 1 else float(optimize.brentq(gap, inside, 1.0))
    return Estimate(theta, low, high, "U / (n₁n₂), Newcombe score interval (method 5)")


def rank_biserial(superiority: Estimate) -> Estimate:
    return Estimate(
        2 * superiority.value - 1,
        2 * superiority.low - 1,
        2 * superiority.high - 1,
        "2θ − 1, interval from θ's",
    )


def spearman_interval(rho: float, n: int) -> Estimate:
    method = "Fisher z, s.e. √(1.06/(n − 3))"
    if abs(rho) >= 1.0:
        return Estimate(rho, rho, rho, method)
    z = math.atanh(rho)
    half = Z * math.sqrt(1.06 / (n - 3))
    return Estimate(rho, math.tanh(z - half), math.tanh(z + half), method)


def binomial_interval(hits: int, n: int) -> tuple[float, float]:
    """Clopper–Pearson exact interval for a proportion (the figures' error bars)."""
    interval = stats.binomtest(hits, n).proportion_ci(CONFIDENCE, method="exact")
    return float(interval.low), float(interval.high)
