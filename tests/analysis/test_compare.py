"""000's tests across experiments, and the local-bias experiment's second window, on
hand-made logs."""

from __future__ import annotations

from typing import Any

import pytest
from scipy import stats

from agent.presets import get_preset
from analysis.analyze import named_tests
from analysis.compare import compare
from analysis.data import Tables
from analysis.metrics import ParticipantMetrics
from analysis.papers import CROSS_EXPERIMENT_TESTS
from analysis.replication import condition_rows
from tests.analysis.rows import steps_for

EPISODE = 20


def goals_at(*ends: int) -> list[tuple[int, str]]:
    """Episodes ending in the water on the given steps (0-based), then 30 open steps."""
    episodes, previous = [], -1
    for end in ends:
        episodes.append((end - previous, "goal"))
        previous = end
    return [*episodes, (30, "open")]


def experiment(slug: str, preset: str, condition: str, runs: list[list[tuple[int, str]]]) -> Tables:
    spec = next(c for c in get_preset(preset).conditions if c.name == condition).run.to_dict()
    rows: dict[str, list[dict[str, Any]]] = {
        "experiments": [{"id": 1, "slug": slug, "name": slug, "preset": preset}],
        "conditions": [{"id": 1, "name": condition, "algorithm": "vi", "gamma": 0.99,
                        "episodic": False, "pit": False, "max_goals": 10}],
        "participants": [], "runs": [], "steps": [], "presses": [],
    }  # fmt: skip
    for i, episodes in enumerate(runs, start=1):
        rows["participants"].append(
            {"id": i, "condition_id": 1, "simulated": False, "earlier_participations": 0}
        )
        rows["runs"].append(
            {"id": i, "participant_id": i, "phase": "training", "end_reason": "goals",
             "run_spec": spec}
        )  # fmt: skip
        steps = steps_for(i, episodes)
        rows["steps"] += steps
        rows["presses"] += [
            {"run_id": i, "seq": k, "value": 1.0, "step_on_screen": k, "auto_repeat": False}
            for k in range(len(steps))
        ]
    return Tables(rows)


TEN_EARLY = goals_at(*range(EPISODE - 1, 10 * EPISODE, EPISODE))  # 10 goals by step 199
FIVE_LATE = goals_at(50, 100, 150, 200, 320)  # the 5th goal after step 300
FIVE_EARLY = goals_at(50, 100, 150, 200, 250)


def test_local_bias_against_the_continuing_task_reads_whole_runs_at_10_goals() -> None:
    local = experiment("lb", "local-bias", "VI-cont", [TEN_EARLY, TEN_EARLY, TEN_EARLY])
    continuing = experiment("ct", "continuing-task", "gamma-0.99", [TEN_EARLY, FIVE_EARLY])
    [found] = compare(continuing, local)  # either order: the declared order is kept
    result = found.result
    assert result.groups == ["lb:VI-cont", "ct:gamma-0.99"]
    assert result.details["hits"] == [3, 1]  # 5 goals is not success at 10, whatever 000's window
    assert result.p_value == pytest.approx(stats.fisher_exact([[3, 0], [1, 1]]).pvalue)
    assert found.to_dict()["paper"]["p"] == 0.1085


def test_episodic_against_continuing_reads_each_experiments_own_window() -> None:
    episodic = experiment("ed", "episodic-discount", "gamma-0", [FIVE_EARLY, FIVE_LATE])
    continuing = experiment("ct", "continuing-task", "gamma-0", [FIVE_EARLY, FIVE_LATE])
    [found] = compare(episodic, continuing)
    # continuing-task's window ends before step 301, so its late 5th goal does not count;
    # the episodic experiment reads its whole run (its stop rule is 5 goals or 300 steps)
    assert found.result.details["hits"] == [2, 1]
    assert found.result.name == "Fisher Success (5)"


def test_experiments_000_did_not_compare_get_no_test() -> None:
    a = experiment("a", "failure-state", "VI-cont", [TEN_EARLY])
    b = experiment("b", "continuing-task", "gamma-0", [TEN_EARLY])
    assert compare(a, b) == []


def test_the_printed_p_values_follow_from_the_stated_counts() -> None:
    first, second = CROSS_EXPERIMENT_TESTS
    assert round(stats.fisher_exact([[10, 0], [19, 4]]).pvalue, 4) == first.p
    # the continuing γ = 0 condition had 20 subjects: no count of them gives .2890
    assert all(
        round(stats.fisher_exact([[10, 0], [k, 20 - k]]).pvalue, 4) != first.p for k in range(21)
    )
    assert round(stats.fisher_exact([[22, 0], [19, 4]]).pvalue, 4) == second.p


def metrics(condition: str, goal_steps: list[int]) -> ParticipantMetrics:
    return ParticipantMetrics(
        participant_id=0, condition=condition, algorithm="vi", gamma=0.99, episodic=False,
        simulated=False, goal_steps=goal_steps, episodes_finished=len(goal_steps),
        success="full" if len(goal_steps) >= 10 else "partial" if goal_steps else "none",
        reached_goal=bool(goal_steps), steps=450,
    )  # fmt: skip


def test_local_bias_reports_5_goals_in_300_steps_beside_10_goals() -> None:
    early = list(range(19, 200, 20))  # 10 goals, 5 by step 99
    late = [310 + 10 * k for k in range(10)]  # 10 goals, none before step 300
    participants = [
        metrics("VI-cont", early), metrics("VI-cont", late),
        metrics("aVI-cont", []), metrics("aVI-cont", []),
    ]  # fmt: skip
    tests = named_tests(
        condition_rows("local-bias"), participants, get_preset("local-bias").analysis
    )
    pair = ["VI-cont", "aVI-cont"]
    ten = next(t for t in tests if t.name == "Fisher Success (10)" and t.groups == pair)
    five = next(
        t
        for t in tests
        if t.name == "Fisher Success (5 in the first 300 steps)" and t.groups == pair
    )
    assert ten.details["hits"] == [2, 0]
    assert five.details["hits"] == [1, 0]
    assert five.family != ten.family  # corrected separately
