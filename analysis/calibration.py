"""``kermitbot calibrate``: fit the ``crowd`` population to how the papers' trainers behaved.

Only statistics of trainer *behaviour* enter the fit, all measured by 001 on its episodic
experiment (the ``episodic-discount`` preset), so the fit simulates that experiment:

* the share of trainers whose reward was predominantly positive (ratio > 1): 66.7 %;
* the share of trained agents whose final Ĥ has a net-positive circuit: 35 of 42;
* Spearman's ρ between discount factor and the trainers' ratio, all trainers: −0.543.

Success rates are never looked at. The fitted parameters (the Beta distributions of positive
bias and of rewarding shortest-path moves, and the adaptation to an unresponsive agent) are
chosen by a grid search minimising the squared distance to those three, each scaled by its
sampling error at the paper's sample size; every candidate is simulated with the same seeds
(common random numbers), so the comparison between candidates is not blurred by sampling
noise. The result, with every other parameter's source, is written as
``docs/calibration.md``.
"""

from __future__ import annotations

import itertools
import json
import math
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats

from agent.presets import get_preset
from agent.trainers import CROWD, CrowdPopulation, misplaced_credit
from analysis.tables import markdown_table
from kermitbot.simulation.batch import SessionJob, SessionOutcome, run_jobs

CALIBRATION_PRESET = "episodic-discount"
COMPLIANT_PRESSES_PER_STEP = 0.02
"""The papers' exclusion: fewer than 2 presses per 100 steps is non-compliance."""
FIT_PER_CONDITION = 30
FIT_SEED = 1
"""The search that chose the built-in values: trainers per γ and seed (``--search``)."""


@dataclass(frozen=True)
class Target:
    key: str
    label: str
    paper: float
    n: int
    source: str

    @property
    def standard_error(self) -> float:
        """Sampling error of the paper's value at its sample size (a proportion's, or a
        Spearman ρ's by Fisher's approximation, 1/√(n − 3), on the ρ scale)."""
        if self.key == "spearman_gamma_ratio":
            return (1 - self.paper**2) / math.sqrt(self.n - 3)
        return math.sqrt(self.paper * (1 - self.paper) / self.n)


FITTED = (
    Target(
        "predominantly_positive",
        "trainers with predominantly positive reward (ratio > 1)",
        28 / 42,
        42,
        "001 §V-B: 66.7 %",
    ),
    Target(
        "positive_circuit",
        "trained agents whose final Ĥ has a positive circuit",
        35 / 42,
        42,
        "001 §V-B: 35 of 42",
    ),
    Target(
        "spearman_gamma_ratio",
        "Spearman ρ, discount factor vs ratio (all trainers)",
        -0.543,
        42,
        "001 §V-B: ρ = −0.543",
    ),
)
CHECKED = (
    Target(
        "negative_with_circuit",
        "trainers not predominantly positive (ratio ≤ 1) whose agent has a positive circuit",
        0.5,
        14,
        "001 §V-B: half",
    ),
    Target(
        "removed_for_feedback",
        "trainers removed for fewer than 2 presses per 100 steps",
        3 / 45,
        45,
        "001 fn. 11: 3 of 45",
    ),
)
"""Behaviour the fit does not use, reported beside the paper's value."""

GRID: dict[str, tuple[float, ...]] = {
    "bias_mean": (0.15, 0.3, 0.5, 0.7),
    "bias_concentration": (0.5, 2.0, 10.0),
    "reward_mean": (0.7, 1.0),
    "adaptation": (0.0, 0.5, 0.9),
    "punisher_share": (0.0, 0.1, 0.2, 0.3),
}
"""An earlier search over reward_mean 0.4–1.0 without punishers preferred 1.0 throughout."""


def ratio(outcome: SessionOutcome) -> float:
    positive = sum(1 for v, _ in outcome.presses if v > 0)
    negative = sum(1 for v, _ in outcome.presses if v < 0)
    if negative:
        return positive / negative
    return math.inf if positive else math.nan


def compliant(outcome: SessionOutcome) -> bool:
    return len(outcome.presses) >= COMPLIANT_PRESSES_PER_STEP * outcome.steps


def behaviour(outcomes: Sequence[SessionOutcome]) -> dict[str, float]:
    """The statistics of ``FITTED`` and ``CHECKED``, as 001 computed them (retained trainers
    only, except the share removed)."""
    retained = [o for o in outcomes if compliant(o)]
    ratios = np.array([ratio(o) for o in retained])
    circuits = np.array([o.positive_circuit for o in retained])
    gammas = np.array([o.gamma for o in retained], dtype=float)
    negative = ratios <= 1  # not predominantly positive: 42 − 28 = 14 trainers in 001
    known = ~np.isnan(ratios)
    rho = stats.spearmanr(gammas[known], ratios[known]).statistic
    rates = [len(o.presses) / o.steps for o in retained]
    return {
        "predominantly_positive": float(np.mean(ratios > 1)),
        "positive_circuit": float(np.mean(circuits)),
        "spearman_gamma_ratio": float(rho),
        "negative_with_circuit": float(np.mean(circuits[negative])) if negative.any() else math.nan,
        "removed_for_feedback": 1 - len(retained) / len(outcomes),
        "max_ratio_without_circuit": float(np.max(ratios[~circuits], initial=0.0)),
        "min_presses_per_step": float(min(rates, default=math.nan)),
        "median_presses_per_step": float(np.median(rates)) if rates else math.nan,
    }


def calibration_jobs(
    population: CrowdPopulation, per_condition: int, seed: int
) -> list[SessionJob]:
    """001's experiment, ``per_condition`` trainers per γ, seeded by position (the same
    seeds for every candidate population)."""
    preset = get_preset(CALIBRATION_PRESET)
    seeds = np.random.SeedSequence(seed).spawn(per_condition * len(preset.conditions))
    jobs = []
    for i, sequence in enumerate(seeds):
        condition = preset.conditions[i % len(preset.conditions)]
        jobs.append(
            SessionJob(
                condition.name,
                condition.run.to_dict(),
                population,
                sequence,
                gamma=condition.run.learner.gamma,
            )
        )
    return jobs


def distance(measured: dict[str, float]) -> float:
    return sum(((measured[t.key] - t.paper) / t.standard_error) ** 2 for t in FITTED)


@dataclass
class Candidate:
    parameters: dict[str, float]
    measured: dict[str, float]

    @property
    def distance(self) -> float:
        return distance(self.measured)


def fit(
    per_condition: int,
    seed: int,
    workers: int | None,
    grid: dict[str, tuple[float, ...]] = GRID,
    report: Callable[[Candidate], None] | None = None,
) -> list[Candidate]:
    """Every grid point's behaviour statistics, best first."""
    names = list(grid)
    points = list(itertools.product(*(grid[n] for n in names)))
    jobs: list[SessionJob] = []
    for values in points:
        population = replace(CROWD, **dict(zip(names, values, strict=True)))  # type: ignore[arg-type]
        jobs += calibration_jobs(population, per_condition, seed)
    outcomes = run_jobs(jobs, workers, desc="calibrating")
    size = len(jobs) // len(points)
    candidates = []
    for k, values in enumerate(points):
        candidate = Candidate(
            dict(zip(names, values, strict=True)), behaviour(outcomes[k * size : (k + 1) * size])
        )
        candidates.append(candidate)
        if report:
            report(candidate)
    return sorted(candidates, key=lambda c: c.distance)


def fmt(value: float | None) -> str:
    return "—" if value is None or math.isnan(value) else f"{value:.3f}"


def parameter_rows(population: CrowdPopulation) -> list[tuple[str, object, str, str]]:
    return [
        ("`bias_mean`", population.bias_mean, "fitted", "mean positive bias (Beta)"),
        (
            "`bias_concentration`",
            population.bias_concentration,
            "fitted",
            "spread of positive bias and of rewarding (Beta α + β)",
        ),
        (
            "`reward_mean`",
            population.reward_mean,
            "fitted; 000: trainers reward when the agent acts as they would have",
            "mean chance of rewarding a shortest-path move when responding (Beta)",
        ),
        (
            "`punisher_share`",
            population.punisher_share,
            "fitted; 000: 'giving only negative reward' as a strategy",
            "trainers who only punish (no reward, no celebration)",
        ),
        (
            "`adaptation`",
            population.adaptation,
            "fitted; 001: trainers adapt to an unresponsive agent",
            "bias lost, punishment gained, once impatient",
        ),
        (
            "reaction delay",
            "Gamma(2.0, 0.28) s",
            "002, Figure 2 (Hockley's reaction times)",
            "from the move shown to the press",
        ),
        (
            "`delay_scale_spread`",
            population.delay_scale_spread,
            "assumption",
            "individual reaction speed: scale ±20 %",
        ),
        (
            "`noncompliant_share`",
            round(population.noncompliant_share, 4),
            "001 fn. 11: 3 of 45 removed",
            "trainers who barely press (and do not celebrate)",
        ),
        (
            "`noncompliant_rate`",
            population.noncompliant_rate,
            "001 fn. 11: 0.01 presses a step",
            "their response chance a step",
        ),
        (
            "`react_range`",
            f"U{population.react_range}",
            "assumption, bounded by 001 fn. 11 (retained > 0.1 a step)",
            "response chance a step, compliant trainers",
        ),
        (
            "punishment of other moves",
            1.0,
            "000: trainers punish what they would not have done",
            "chance, when responding and not forgiven by bias",
        ),
        (
            "`patience`",
            40,
            "assumption: about twice the 19-step shortest path",
            "steps without the water before adapting",
        ),
        (
            "`celebration_mean`",
            population.celebration_mean,
            "assumption; 000: trainers reward 'highly' at the goal",
            "rewards at the water: 1 + Poisson(mean − 1)",
        ),
        (
            "bursts",
            "15 %, 2–3 presses, 0.12 s apart",
            "assumption; 002: rate conveys intensity",
            "responses of several presses",
        ),
        ("`mistake_rate`", 0.02, "assumption", "a press of the wrong key"),
    ]


def calibration_markdown(
    population: CrowdPopulation,
    measured: dict[str, float],
    per_condition: int,
    seed: int,
    grid: dict[str, tuple[float, ...]] | None,
) -> str:
    before, after = misplaced_credit()
    lines = [
        "# The `crowd` population: parameters, sources and fit",
        "",
        "Written by `kermitbot calibrate` (`analysis/calibration.py`); do not edit by hand.",
        "",
        "Simulated trainers are calibrated on **how the papers' trainers behaved**, never on",
        "how well their agents did. The free parameters are fitted to three behaviour",
        "statistics that 001 measured on its episodic experiment, by simulating that",
        f"experiment (`{CALIBRATION_PRESET}`) for every point of the grid below",
        f"({FIT_PER_CONDITION} trainers per γ, seed {FIT_SEED}, the same seeds for every point)",
        "and keeping the point closest to the paper's values, each difference scaled by the",
        "value's sampling error at the paper's sample size. The statistics below measure the",
        f"chosen point again on {per_condition} trainers per γ (seed {seed}). Outcomes (success",
        "by condition, the named tests) are then compared as a held-out check in the",
        "replication table (`kermitbot replicate`, README).",
        "",
        "## Parameters",
        "",
    ]
    header = ["parameter", "value", "source", "what it is"]
    lines += markdown_table(header, parameter_rows(population))
    lines += [
        "",
        "## Fitted behaviour against the paper's",
        "",
    ]
    rows: list[list[object]] = [
        [
            f"{t.label} ({t.source})",
            f"{t.paper:.3f}",
            fmt(measured[t.key]),
            f"±{t.standard_error:.3f}",
            used,
        ]
        for t, used in [(t, "yes") for t in FITTED] + [(t, "no (check)") for t in CHECKED]
    ]
    rows += [
        [
            "largest ratio of a trainer whose agent has no positive circuit (001: all below 0.63)",
            "< 0.63", fmt(measured["max_ratio_without_circuit"]), "", "no (check)",
        ],
        [
            "fewest presses a step of a retained trainer (001 fn. 11: above 0.1)",
            "> 0.1", fmt(measured["min_presses_per_step"]), "", "no (check)",
        ],
    ]  # fmt: skip
    header = ["statistic", "paper", "simulated", "paper's sampling error", "used in the fit"]
    lines += markdown_table(header, rows)
    missed = [
        t
        for t in FITTED + CHECKED
        if not math.isnan(measured[t.key]) and abs(measured[t.key] - t.paper) > 2 * t.standard_error
    ]
    lines += [
        "",
        "## Where the fit falls short",
        "",
        *(
            [
                f"* {t.label}: {fmt(measured[t.key])} against the paper's {t.paper:.3f}, more "
                f"than twice its sampling error (±{t.standard_error:.3f})."
                for t in missed
            ]
            or ["* Every statistic is within twice the paper's sampling error."]
        ),
        "",
        "## Derived, not measured by the papers",
        "",
        "* Median presses a step of retained trainers: "
        f"{fmt(measured['median_presses_per_step'])}.",
        f"* With 002's delay and the credit window of 0.15–0.40 s, {100 * before:.1f} % of a",
        f"  press's credit lands on the move before the one reacted to, and {100 * after:.1f} %",
        "  on the move after it (`agent.trainers.misplaced_credit`).",
    ]
    if grid:
        lines += [
            "",
            "## Grid searched",
            "",
            *(
                f"* `{name}`: {', '.join(f'{v:g}' for v in values)}"
                for name, values in grid.items()
            ),
        ]
    return "\n".join(lines) + "\n"


def main_calibrate(
    out: Path, per_condition: int, seed: int, workers: int | None, search: bool
) -> CrowdPopulation:
    """Fit (with ``search``) or only measure the crowd population; write the table. The
    search prints its best points; the built-in ``CROWD`` is then set to the first."""
    population = CROWD
    if search:
        candidates = fit(per_condition, seed, workers)
        population = replace(CROWD, **candidates[0].parameters)  # type: ignore[arg-type]
        for candidate in candidates[:10]:
            print(json.dumps(candidate.parameters), f"distance {candidate.distance:.2f}")
    outcomes = run_jobs(
        calibration_jobs(population, per_condition, seed), workers, desc="measuring"
    )
    measured = behaviour(outcomes)
    out.write_text(calibration_markdown(population, measured, per_condition, seed, GRID))
    print(json.dumps({"population": asdict(population), "measured": measured}, default=str))
    return population


def measured_behaviour(
    population: CrowdPopulation, per_condition: int, seed: int, workers: int | None = None
) -> dict[str, Any]:
    return behaviour(run_jobs(calibration_jobs(population, per_condition, seed), workers))
