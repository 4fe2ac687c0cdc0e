"""Per-participant metrics and exclusions on hand-built logs, one convention at a time."""

from __future__ import annotations

import math
from typing import Any

from agent.presets import AnalysisWindow, get_preset
from analysis.data import Tables
from analysis.metrics import participant_metrics, window_for
from tests.analysis.rows import steps_for

SPEC = get_preset("continuing-task").conditions[3].run.to_dict()
WHOLE_RUN = AnalysisWindow(threshold=2, max_steps=None, max_episodes=None)


def presses(
    run_id: int, values: list[int], every: int = 1, repeat: bool = False
) -> list[dict[str, Any]]:
    return [
        {
            "run_id": run_id,
            "seq": i,
            "value": float(v),
            "step_on_screen": i * every,
            "auto_repeat": repeat,
        }
        for i, v in enumerate(values)
    ]


def tables(
    *participants: tuple[dict[str, Any], list[tuple[int, str]] | None, list[dict[str, Any]], str],
) -> Tables:
    rows: dict[str, list[dict[str, Any]]] = {
        "experiments": [
            {"id": 1, "slug": "x", "name": "x", "study": "x", "preset": None, "status": "open"}
        ],
        "conditions": [
            {
                "id": 1,
                "name": "c",
                "algorithm": "vi",
                "gamma": 0.99,
                "episodic": False,
                "pit": False,
                "max_goals": 10,
                "target_participants": 25,
            }
        ],
        "participants": [],
        "runs": [],
        "steps": [],
        "presses": [],
    }
    for i, (extra, episodes, feedback, end_reason) in enumerate(participants, start=1):
        rows["participants"].append(
            {"id": i, "condition_id": 1, "simulated": False, "earlier_participations": 0, **extra}
        )
        if episodes is not None:
            rows["runs"].append(
                {
                    "id": i,
                    "participant_id": i,
                    "phase": "training",
                    "end_reason": end_reason,
                    "run_spec": SPEC,
                }
            )
            rows["steps"] += steps_for(i, episodes)
            rows["presses"] += [{**f, "run_id": i} for f in feedback]
    return Tables(rows)


def test_never_reaching_the_goal_is_censored_at_the_window_length() -> None:
    (m,) = participant_metrics(
        tables(({}, [(300, "open")], presses(1, [1] * 10, 30), "steps")), WHOLE_RUN, False
    )
    assert m.excluded is None
    assert (m.episodes_finished, m.reached_goal, m.time_to_first_goal, m.success) == (
        0,
        False,
        300,
        "none",
    )


def test_time_to_goal_episodes_and_success_levels() -> None:
    data = tables(
        ({}, [(40, "goal"), (19, "goal"), (30, "open")], presses(1, [1, -1, 1, 1], 20), "steps"),
        ({}, [(25, "goal"), (70, "open")], presses(2, [1, 1, -1], 30), "steps"),
    )
    full, partial = participant_metrics(data, WHOLE_RUN, False)
    assert (full.time_to_first_goal, full.episodes_finished, full.success) == (40, 2, "full")
    assert (partial.time_to_first_goal, partial.success) == (25, "partial")
    assert (full.positive, full.negative, full.ratio) == (3, 1, 3.0)


def test_no_negative_feedback_gives_an_infinite_ratio_and_none_at_all_nan() -> None:
    data = tables(
        ({}, [(100, "open")], presses(1, [1, 1, 1], 30), "steps"),
        ({}, [(100, "open")], [], "steps"),
    )
    positive_only, silent = participant_metrics(data, WHOLE_RUN, False)
    assert positive_only.ratio == math.inf
    assert (
        math.isnan(silent.ratio) and silent.excluded == "non-compliant (< 2 presses per 100 steps)"
    )


def test_relapse_after_a_minimal_episode() -> None:
    data = tables(
        (
            {},
            [(30, "goal"), (19, "goal"), (19, "goal"), (25, "goal"), (5, "open")],
            presses(1, [1] * 9, 10),
            "steps",
        ),
        ({}, [(19, "goal"), (19, "goal"), (10, "open")], presses(2, [1] * 9, 5), "steps"),
        ({}, [(19, "goal"), (30, "open")], presses(3, [1] * 9, 5), "steps"),
        ({}, [(25, "goal"), (30, "goal")], presses(4, [1] * 9, 5), "steps"),
    )
    relapsed, steady, unfinished_longer, never_optimal = participant_metrics(data, WHOLE_RUN, False)
    assert (relapsed.had_optimal_episode, relapsed.relapses, relapsed.relapsed) == (True, 1, True)
    assert (steady.had_optimal_episode, steady.relapsed) == (
        True,
        False,
    )  # 10 steps in: still on time
    assert unfinished_longer.relapses == 1
    assert (never_optimal.had_optimal_episode, never_optimal.relapsed) == (False, False)


def test_only_a_minimal_episode_among_the_first_five_counts_for_relapse() -> None:
    """000: "of the 11 agents that finish an episode in minimal time during the first five
    episodes …": a first minimal episode as the sixth puts the agent outside the test."""
    late = [(30, "goal")] * 5 + [(19, "goal"), (40, "goal")]
    fifth = [(30, "goal")] * 4 + [(19, "goal"), (40, "goal")]
    data = tables(
        ({}, late, presses(1, [1] * 9, 10), "steps"),
        ({}, fifth, presses(2, [1] * 9, 10), "steps"),
    )
    outside, inside = participant_metrics(data, WHOLE_RUN, False)
    assert (outside.had_optimal_episode, outside.relapses) == (False, 0)
    assert (inside.had_optimal_episode, inside.relapses) == (True, 1)


def test_exclusion_reasons() -> None:
    fine = ([(100, "open")], presses(0, [1, -1, 1], 30), "steps")
    data = tables(
        ({"simulated": True}, *fine),
        ({"earlier_participations": 1}, *fine),
        ({}, [(50, "open")], presses(0, [1, 1, 1], 10), "abandoned"),
        ({}, None, [], ""),
        ({}, [(300, "open")], presses(0, [1, 1, 1, 1, 1], 50), "steps"),  # 5 per 300 steps
        ({}, [(300, "open")], presses(0, [1] * 30, 1, repeat=True), "steps"),  # repeats don't count
        ({}, *fine),
    )
    reasons = [m.excluded for m in participant_metrics(data, WHOLE_RUN, False)]
    assert reasons == [
        "simulated",
        "repeat participation",
        "incomplete",
        "incomplete",
        "non-compliant (< 2 presses per 100 steps)",
        "non-compliant (< 2 presses per 100 steps)",
        None,
    ]
    assert participant_metrics(data, WHOLE_RUN, include_simulated=True)[0].excluded is None


def test_continuing_task_window_is_5_episodes_before_step_301() -> None:
    window = window_for("continuing-task", [])
    assert (window.threshold, window.max_steps, window.max_episodes) == (5, 300, 5)
    many_goals = [(20, "goal")] * 8 + [(100, "open")]
    late = [(290, "open"), (20, "goal"), (20, "goal")]
    data = tables(
        ({}, many_goals, presses(1, [1] * 20, 10), "steps"),
        ({}, late, presses(2, [1, -1] * 10, 15), "steps"),
    )
    early, slow = participant_metrics(data, window, False)
    assert (early.window_steps, early.episodes_finished, early.success) == (100, 5, "full")
    assert early.positive == 10  # presses on steps 0, 10, …, 90 only
    assert (
        slow.window_steps,
        slow.episodes_finished,
        slow.reached_goal,
        slow.time_to_first_goal,
    ) == (300, 0, False, 300)


def test_windows_of_the_other_presets() -> None:
    assert window_for("episodic-discount", []).threshold == 5
    assert window_for("local-bias", []).threshold == 10
    assert window_for("failure-state", []).max_steps is None
    assert window_for(None, [{"max_goals": 3}]).threshold == 3
