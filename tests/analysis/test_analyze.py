"""The named tests as each paper defines them, on hand-made participants."""

from __future__ import annotations

import pytest
from scipy import stats

from agent.presets import get_preset
from analysis.analyze import named_tests, time_to_goal_summary
from analysis.metrics import ParticipantMetrics
from analysis.replication import condition_rows

# (γ, success, ratio): the partial successes reached the goal without finishing 5 episodes
TRAINERS = [
    (0.0, "full", 0.5), (0.0, "full", 0.8), (0.0, "partial", 3.0),
    (0.7, "full", 0.9), (0.7, "partial", 2.5), (0.7, "none", 4.0),
    (0.9, "full", 1.2), (0.9, "partial", 2.0), (0.9, "none", 5.0),
    (0.99, "partial", 1.5), (0.99, "full", 1.1), (0.99, "none", 6.0),
    (1.0, "partial", 1.8), (1.0, "full", 1.3), (1.0, "none", 7.0),
]  # fmt: skip


def participants() -> list[ParticipantMetrics]:
    return [
        ParticipantMetrics(
            participant_id=i,
            condition=f"gamma-{gamma:g}",
            algorithm="vi",
            gamma=gamma,
            episodic=True,
            simulated=False,
            success=success,
            reached_goal=success != "none",
            episodes_finished={"none": 0, "partial": 2, "full": 5}[success],
            ratio=ratio,
        )
        for i, (gamma, success, ratio) in enumerate(TRAINERS)
    ]


def spearman_test(preset: str, label: str) -> tuple[int, float]:
    tests = named_tests(condition_rows(preset), participants(), get_preset(preset).analysis)
    found = next(t for t in tests if t.name == label)
    assert found.statistic is not None
    return found.n[0], found.statistic


def test_001_correlates_gamma_with_the_ratios_of_goal_reaching_trainers() -> None:
    n, rho = spearman_test(
        "episodic-discount",
        "Spearman discount factor vs ratio (goal-reaching trainers, with γ = 1)",
    )
    reached = [(g, r) for g, s, r in TRAINERS if s != "none"]
    assert n == len(reached) == 11
    assert rho == pytest.approx(stats.spearmanr(*zip(*reached, strict=True)).statistic)


def test_000_correlates_gamma_with_the_ratios_of_fully_successful_trainers() -> None:
    n, rho = spearman_test(
        "continuing-task", "Spearman discount factor vs ratio (successful trainers, with γ = 1)"
    )
    full = [(g, r) for g, s, r in TRAINERS if s == "full"]
    assert n == len(full) == 6
    assert rho == pytest.approx(stats.spearmanr(*zip(*full, strict=True)).statistic)


def test_time_to_goal_is_summarised_over_agents_that_reached_it_with_the_censored_counted() -> None:
    people = participants()[:4]
    for m, steps, reached in zip(
        people, (40, 101, 300, 300), (True, True, False, False), strict=True
    ):
        m.time_to_first_goal, m.reached_goal = steps, reached
    summary = time_to_goal_summary(people)
    # by hand: the censored 300s are not means of anything
    assert summary == {"reached": 2, "censored": 2, "mean": 70.5, "median": 70.5}
    assert time_to_goal_summary([]) == {"reached": 0, "censored": 0, "mean": None, "median": None}
