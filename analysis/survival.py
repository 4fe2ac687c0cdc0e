"""Time to the first goal as survival data: a run that never reached the water is censored at
its window's end. Kaplan–Meier curves per condition and the log-rank test between two, an
analysis besides the papers' (which rank censored runs last in a Mann–Whitney test)."""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
from scipy import stats

from analysis.effects import CONFIDENCE
from analysis.metrics import ParticipantMetrics
from analysis.stats import TestResult, not_computed

LOGRANK = "Log-rank Time To Goal"


@dataclass
class SurvivalCurve:
    """S(t): the share of runs that had not reached the water by step t (a step function,
    constant after each of ``times``), with a pointwise interval."""

    condition: str
    times: list[float]
    survival: list[float]
    low: list[float]
    high: list[float]
    censored_at: list[float]
    """Where runs were censored (marked on the plot)."""
    n: int


def censored_data(group: list[ParticipantMetrics]) -> stats.CensoredData:
    reached = [float(m.time_to_first_goal or 0) for m in group if m.reached_goal]
    censored = [float(m.time_to_first_goal or 0) for m in group if not m.reached_goal]
    return stats.CensoredData(uncensored=reached, right=censored)


def kaplan_meier(condition: str, group: list[ParticipantMetrics]) -> SurvivalCurve | None:
    if not group:
        return None
    reached = [m for m in group if m.reached_goal]
    censored_at = [float(m.time_to_first_goal or 0) for m in group if not m.reached_goal]
    if not reached:
        return SurvivalCurve(condition, [0.0], [1.0], [1.0], [1.0], censored_at, len(group))
    sf = stats.ecdf(censored_data(group)).sf
    with warnings.catch_warnings():
        # the log-log interval is undefined where S(t) is 0 or 1; those bounds are filled below
        warnings.filterwarnings("ignore", "The confidence interval is undefined", RuntimeWarning)
        interval = sf.confidence_interval(CONFIDENCE, method="log-log")
    times = [0.0, *sf.quantiles.tolist()]
    low = np.nan_to_num(interval.low.probabilities, nan=0.0)
    high = np.nan_to_num(interval.high.probabilities, nan=1.0)
    return SurvivalCurve(
        condition,
        times,
        [1.0, *sf.probabilities.tolist()],
        [1.0, *low.tolist()],
        [1.0, *high.tolist()],
        censored_at,
        len(group),
    )


def logrank(
    groups: tuple[str, str], x: list[ParticipantMetrics], y: list[ParticipantMetrics]
) -> TestResult:
    """Two-sided log-rank test of time to first goal between two conditions."""
    method = "log-rank test, two-sided, χ² with 1 degree of freedom (censored at window end)"
    n = [len(x), len(y)]
    if min(n) < 2:
        return not_computed(LOGRANK, list(groups), n, method, "fewer than 2 runs in a group")
    if not any(m.reached_goal for m in (*x, *y)):
        return not_computed(LOGRANK, list(groups), n, method, "no run reached the water")
    result = stats.logrank(censored_data(x), censored_data(y), alternative="two-sided")
    # the statistic is signed (observed − expected goals of the first group, standardised):
    # positive means the first group reached the water sooner
    z = float(result.statistic)
    better = None if z == 0 else groups[0 if z > 0 else 1]
    return TestResult(
        LOGRANK, list(groups), n, z, float(result.pvalue), method, better,
        statistic_name="z",
        details={"reached": [sum(m.reached_goal for m in x), sum(m.reached_goal for m in y)]},
    )  # fmt: skip
