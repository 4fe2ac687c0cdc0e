"""``analysis power``: participants per condition for a named test to reach a power.

By simulation: a pool of simulated trainers is trained in each of the two conditions once
(``--pool`` per condition, the population's trainers, the preset's conditions and analysis
window, the papers' exclusions); a study of N per condition is then N analysed trainers drawn
from each pool with replacement, and the power at N is the share of ``--studies`` such
studies whose test has p < α. Drawing from a pool instead of simulating every study afresh
makes a curve of many N cost one pool; the pool is itself a sample of the population, so
the estimate carries two uncertainties, both reported: the Monte Carlo error of the share
(binomial, over studies) and the pool's (by re-running the curve on bootstrap replicates of
the pools).

For Fisher's exact test the power at the pools' success rates is also computed exactly
(``fisher_power``: the sum over all outcomes of two binomials), so the simulation can be
checked against it.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy import stats

from analysis.metrics import ParticipantMetrics, outcome_metrics
from analysis.stats import fisher_exact, mann_whitney
from analysis.tables import markdown_table


@dataclass(frozen=True)
class PowerTest:
    key: str
    title: str
    p_value: Callable[
        [Sequence[ParticipantMetrics], Sequence[ParticipantMetrics], int], float | None
    ]


@functools.lru_cache(maxsize=200_000)
def fisher_p(a: int, c: int, n1: int, n2: int) -> float | None:
    """The analysis's Fisher p-value of a table; a study's depends on nothing else, so
    thousands of simulated studies need only the distinct tables."""
    return fisher_exact("Fisher Success", ("a", "b"), (a, c), (n1, n2), effects=False).p_value


def _fisher(
    a: Sequence[ParticipantMetrics], b: Sequence[ParticipantMetrics], _: int
) -> float | None:
    hits = (sum(m.success == "full" for m in a), sum(m.success == "full" for m in b))
    return fisher_p(hits[0], hits[1], len(a), len(b))


def _mwu(field_name: str, higher: bool) -> Callable[..., float | None]:
    def p(a: Sequence[ParticipantMetrics], b: Sequence[ParticipantMetrics], _: int) -> float | None:
        x = [float(getattr(m, field_name) or 0) for m in a]
        y = [float(getattr(m, field_name) or 0) for m in b]
        return mann_whitney("MWU", ("a", "b"), x, y, higher, effects=False).p_value

    return p


POWER_TESTS: dict[str, PowerTest] = {
    t.key: t
    for t in (
        PowerTest("fisher-success", "Fisher Success", _fisher),
        PowerTest(
            "mwu-episodes-finished", "MWU Episodes Finished", _mwu("episodes_finished", True)
        ),
        PowerTest("mwu-time-to-goal", "MWU Time To Goal", _mwu("time_to_first_goal", False)),
    )
}


def binomial_pmf(n: int, p: float) -> np.ndarray:
    return np.asarray(stats.binom.pmf(np.arange(n + 1), n, p), dtype=float)


def fisher_power(p1: float, p2: float, n1: int, n2: int, alpha: float = 0.05) -> float:
    """Exact power of the two-sided Fisher's exact test (``analysis.stats``) for two
    binomial success rates: the probability, over every pair of success counts, that the
    test rejects at ``alpha``."""
    f1, f2 = binomial_pmf(n1, p1), binomial_pmf(n2, p2)
    power = 0.0
    for a in range(n1 + 1):
        for c in range(n2 + 1):
            weight = f1[a] * f2[c]
            if weight < 1e-15:
                continue
            p = fisher_p(a, c, n1, n2)
            if p is not None and p < alpha:
                power += weight
    return power


@dataclass
class PowerPoint:
    n: int
    power: float
    monte_carlo_se: float
    pool_low: float
    pool_high: float
    exact: float | None = None
    """Fisher: the exact power at the pools' success rates."""


@dataclass
class PowerCurve:
    test: str
    groups: tuple[str, str]
    alpha: float
    target: float
    studies: int
    pool_sizes: tuple[int, int]
    pool_success: tuple[float, float]
    points: list[PowerPoint] = field(default_factory=list)

    @property
    def required(self) -> int | None:
        """The smallest N of the curve whose estimated power reaches the target."""
        return next((p.n for p in self.points if p.power >= self.target), None)

    @property
    def required_range(self) -> tuple[int | None, int | None]:
        """The same, by the pool's optimistic and pessimistic bounds."""
        high = next((p.n for p in self.points if p.pool_high >= self.target), None)
        low = next((p.n for p in self.points if p.pool_low >= self.target), None)
        return high, low

    def to_dict(self) -> dict[str, Any]:
        return {
            "test": self.test,
            "groups": list(self.groups),
            "alpha": self.alpha,
            "target_power": self.target,
            "studies_per_n": self.studies,
            "pool_sizes": list(self.pool_sizes),
            "pool_success_rates": list(self.pool_success),
            "required_n": self.required,
            "required_n_range": list(self.required_range),
            "points": [vars(p) for p in self.points],
        }


def rejection_rate(
    test: PowerTest,
    a: Sequence[ParticipantMetrics],
    b: Sequence[ParticipantMetrics],
    n: int,
    studies: int,
    alpha: float,
    rng: np.random.Generator,
) -> float:
    rejected = 0
    for _ in range(studies):
        x = [a[i] for i in rng.integers(len(a), size=n)]
        y = [b[i] for i in rng.integers(len(b), size=n)]
        p = test.p_value(x, y, n)
        rejected += p is not None and p < alpha
    return rejected / studies


def power_curve(
    test_key: str,
    groups: tuple[str, str],
    pools: tuple[Sequence[ParticipantMetrics], Sequence[ParticipantMetrics]],
    ns: Sequence[int],
    studies: int = 200,
    alpha: float = 0.05,
    target: float = 0.8,
    seed: int = 0,
    pool_replicates: int = 10,
    progress: Callable[[Sequence[int]], Any] = lambda ns: ns,
) -> PowerCurve:
    """Estimated power at each N, with its Monte Carlo error and its range over
    ``pool_replicates`` bootstrap replicates of the pools (10th–90th percentile)."""
    test = POWER_TESTS[test_key]
    a, b = pools
    if not a or not b:
        raise ValueError("a pool has no analysed trainers: every simulated trainer was excluded")
    rng = np.random.default_rng(seed)
    success = (
        float(np.mean([m.success == "full" for m in a])),
        float(np.mean([m.success == "full" for m in b])),
    )
    curve = PowerCurve(test.title, groups, alpha, target, studies, (len(a), len(b)), success)
    replicates = [
        (
            [a[i] for i in rng.integers(len(a), size=len(a))],
            [b[i] for i in rng.integers(len(b), size=len(b))],
        )
        for _ in range(pool_replicates)
    ]
    for n in progress(ns):
        power = rejection_rate(test, a, b, n, studies, alpha, rng)
        spread = [rejection_rate(test, ra, rb, n, studies, alpha, rng) for ra, rb in replicates]
        low, high = np.percentile(spread, [10, 90]) if spread else (power, power)
        exact = fisher_power(*success, n, n, alpha) if test_key == "fisher-success" else None
        curve.points.append(
            PowerPoint(
                n, power, math.sqrt(power * (1 - power) / studies), float(low), float(high), exact
            )
        )
    return curve


def simulated_pools(
    preset: str,
    population: Any,
    groups: tuple[str, str],
    pool: int,
    seed: int = 0,
    workers: int | None = None,
    progress: bool = True,
) -> tuple[list[ParticipantMetrics], list[ParticipantMetrics]]:
    """``pool`` simulated trainers of ``population`` in each of the two conditions, measured
    and excluded as the analysis does; the analysed ones."""
    from agent.presets import get_preset
    from kermitbot.simulation.batch import SessionJob, run_jobs

    found = {c.name: c for c in get_preset(preset).conditions}
    for name in groups:
        if name not in found:
            raise ValueError(
                f"preset {preset!r} has no condition {name!r}; conditions: {', '.join(found)}"
            )
    jobs = []
    for k, name in enumerate(groups):
        condition = found[name]
        for sequence in np.random.SeedSequence([seed, k]).spawn(pool):
            jobs.append(
                SessionJob(
                    name, condition.run.to_dict(), population, sequence, condition.run.learner.gamma
                )
            )
    outcomes = run_jobs(jobs, workers, desc="simulating pools" if progress else None)
    window = get_preset(preset).analysis
    metrics = [outcome_metrics(o, window, i) for i, o in enumerate(outcomes)]
    return (
        [m for m in metrics[:pool] if m.excluded is None],
        [m for m in metrics[pool:] if m.excluded is None],
    )


def power_markdown(curve: PowerCurve, preset: str, population: str, evidence: str) -> str:
    high, low = curve.required_range
    largest = curve.points[-1].n if curve.points else 0

    def beyond(n: int | None) -> str:
        return str(n) if n is not None else f"more than {largest}"

    lines = [
        f"# Power of {curve.test}: {curve.groups[0]} vs {curve.groups[1]} (`{preset}`)",
        "",
        f"Population `{population}`: {evidence}",
        "",
        f"Pools: {curve.pool_sizes[0]} and {curve.pool_sizes[1]} analysed simulated trainers; "
        f"full success rates {curve.pool_success[0]:.3f} and {curve.pool_success[1]:.3f}. "
        f"{curve.studies} simulated studies per N, α = {curve.alpha}.",
        "",
        f"**Participants per condition for power {curve.target}: {beyond(curve.required)}** "
        f"(by the pools' 10th–90th percentile: {beyond(high)} to {beyond(low)}).",
        "",
    ]
    header = [
        "N per condition", "power", "Monte Carlo SE", "pool range (10–90 %)",
        "exact (Fisher, pools' rates)",
    ]  # fmt: skip
    rows = [
        [
            p.n,
            f"{p.power:.3f}",
            f"{p.monte_carlo_se:.3f}",
            f"{p.pool_low:.3f}–{p.pool_high:.3f}",
            "—" if p.exact is None else f"{p.exact:.3f}",
        ]
        for p in curve.points
    ]
    return "\n".join(lines + markdown_table(header, rows)) + "\n"


def power_figure(curve: PowerCurve, path: Any) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ns = [p.n for p in curve.points]
    figure, ax = plt.subplots(figsize=(6, 3.8))
    low = [p.pool_low for p in curve.points]
    high = [p.pool_high for p in curve.points]
    ax.fill_between(ns, low, high, color="#8fbbe0", alpha=0.5, label="pool uncertainty (10–90 %)")
    power = [p.power for p in curve.points]
    error = [1.96 * p.monte_carlo_se for p in curve.points]
    ax.errorbar(ns, power, yerr=error, color="#2b6cb0", marker="o", ms=3, label="±1.96 SE")
    if all(p.exact is not None for p in curve.points):
        ax.plot(
            ns,
            [p.exact or 0.0 for p in curve.points],
            color="#c53030",
            ls="--",
            label="exact, pools' rates",
        )
    ax.axhline(curve.target, color="#555", lw=0.8, ls=":")
    ax.set_xlabel("participants per condition")
    ax.set_ylabel("power")
    ax.set_ylim(0, 1.02)
    ax.set_title(f"{curve.test}: {curve.groups[0]} vs {curve.groups[1]}")
    ax.legend(loc="lower right", fontsize=8)
    figure.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(figure)
