"""Kaplan–Meier, log-rank and learning curves on hand-made runs, against hand computation."""

from __future__ import annotations

import math

import pytest
from scipy import stats

from analysis.curves import goals_curve
from analysis.metrics import ParticipantMetrics
from analysis.survival import kaplan_meier, logrank


def run(time: int, reached: bool, goals: list[int] | None = None) -> ParticipantMetrics:
    return ParticipantMetrics(
        participant_id=0, condition="c", algorithm="vi", gamma=0.99, episodic=False,
        simulated=False, time_to_first_goal=time, reached_goal=reached,
        goal_steps=goals or [], steps=10,
    )  # fmt: skip


def survival_at(curve: object, t: float) -> float:
    times, values = curve.times, curve.survival  # type: ignore[attr-defined]
    return float([v for s, v in zip(times, values, strict=True) if s <= t][-1])


def test_kaplan_meier_by_hand() -> None:
    # times 1, 2 (censored), 3, 4 (censored): S(1) = 3/4; at 3, 2 at risk, one reaches: 3/8
    curve = kaplan_meier("c", [run(1, True), run(2, False), run(3, True), run(4, False)])
    assert curve is not None
    assert survival_at(curve, 0.5) == 1.0
    assert survival_at(curve, 1) == pytest.approx(0.75)
    assert survival_at(curve, 2.5) == pytest.approx(0.75)
    assert survival_at(curve, 3) == pytest.approx(0.375)
    assert curve.censored_at == [2.0, 4.0]
    assert all(
        lo <= s <= hi for lo, s, hi in zip(curve.low, curve.survival, curve.high, strict=True)
    )


def test_no_run_reaching_the_water_is_a_flat_curve() -> None:
    curve = kaplan_meier("c", [run(300, False), run(300, False)])
    assert curve is not None and curve.survival == [1.0] and curve.censored_at == [300.0, 300.0]


def test_log_rank_by_hand() -> None:
    """A = 1, 2; B = 3, 4, none censored. At t = 1: 4 at risk, 2 of A: E = 1/2, V = 1/4;
    t = 2: 3 at risk, 1 of A: E = 1/3, V = 2/9; later A has no one at risk. O − E = 7/6,
    z = (7/6) / √(17/36)."""
    result = logrank(("A", "B"), [run(1, True), run(2, True)], [run(3, True), run(4, True)])
    z = (7 / 6) / math.sqrt(17 / 36)
    assert result.statistic == pytest.approx(z)
    assert result.p_value == pytest.approx(2 * stats.norm.sf(z))
    assert result.better == "A"  # reached the water sooner
    swapped = logrank(("B", "A"), [run(3, True), run(4, True)], [run(1, True), run(2, True)])
    assert swapped.statistic == pytest.approx(-z) and swapped.better == "A"


def test_log_rank_says_why_it_cannot_be_computed() -> None:
    assert logrank(("A", "B"), [run(1, True)], [run(2, True), run(3, True)]).note
    never = [run(300, False), run(300, False)]
    assert "no run reached" in (logrank(("A", "B"), never, never).note or "")


def test_learning_curve_counts_goals_by_step_with_a_t_interval() -> None:
    runs = [run(2, True, [1, 3]), run(1, True, [0, 1, 2]), run(5, False, [])]
    curve = goals_curve("c", runs, 4)
    # goals reached by the end of steps 1..4: (0, 1, 1, 2), (1, 2, 3, 3), (0, 0, 0, 0)
    assert curve.mean == pytest.approx([1 / 3, 1.0, 4 / 3, 5 / 3])
    half = stats.t.ppf(0.975, 2) * stats.tstd([2, 3, 0]) / math.sqrt(3)
    assert curve.high[3] - curve.mean[3] == pytest.approx(half)
