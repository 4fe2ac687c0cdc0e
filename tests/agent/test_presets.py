from __future__ import annotations

from agent.presets import PRESETS, get_preset


def test_presets_match_reference_table() -> None:
    epis = get_preset("episodic-discount")
    assert [c.run.learner.gamma for c in epis.conditions] == [0.0, 0.7, 0.9, 0.99, 1.0]
    assert all(c.run.task.episodic and c.run.learner.algorithm == "vi" for c in epis.conditions)
    assert {(c.run.stop.max_goals, c.run.stop.max_steps) for c in epis.conditions} == {(5, 300)}

    cont = get_preset("continuing-task")
    assert all(not c.run.task.episodic for c in cont.conditions)
    assert {(c.run.stop.max_goals, c.run.stop.max_steps) for c in cont.conditions} == {(10, 450)}

    local = get_preset("local-bias")
    assert [(c.name, c.algorithm, c.run.task.episodic) for c in local.conditions] == [
        ("VI-cont", "vi", False),
        ("aVI-cont", "avi", False),
        ("aVI-epis", "avi", True),
    ]
    fail = get_preset("failure-state")
    assert len(fail.conditions) == 4
    assert all(c.run.task.pit and c.instruction_variant == "pit" for c in fail.conditions)
    assert {(c.run.stop.max_goals, c.run.stop.max_steps) for c in fail.conditions} == {(None, 450)}
    assert all(
        c.run.learner.gamma == 0.99
        for p in ("local-bias", "failure-state")
        for c in PRESETS[p].conditions
    )


def test_the_continuing_task_window_is_five_episodes_before_step_301() -> None:
    window = get_preset("continuing-task").analysis
    goals = [False] * 450
    for step in (10, 50, 100, 150, 200, 250):
        goals[step] = True
    assert window.end(goals) == 201  # cut after the fifth goal, at step 200
    assert window.episodes_finished(goals) == 5
    late = [False] * 450
    late[299] = late[300] = True  # step 300 is outside: the window is steps 0-299
    assert window.end(late) == 300 and window.episodes_finished(late) == 1


def test_the_other_presets_read_whole_runs_with_their_thresholds() -> None:
    thresholds = {name: PRESETS[name].analysis.threshold for name in PRESETS}
    assert thresholds == {
        "episodic-discount": 5,
        "continuing-task": 5,
        "local-bias": 10,
        "failure-state": 10,
        "big-maze": 5,
        "nexi-knn": 10,
    }
    goals = [True] * 7 + [False] * 3
    assert get_preset("local-bias").analysis.end(goals) == 10


def test_the_nexi_preset_compares_the_reward_models() -> None:
    nexi = get_preset("nexi-knn")
    assert [(c.name, c.run.learner.reward_model, c.run.learner.gamma) for c in nexi.conditions] == [
        ("kNN-TAMER", "knn", 0.0),
        ("linear-TAMER", "linear", 0.0),
        ("kNN-VI-cont", "knn", 0.99),
    ]
    assert {(c.run.stop.max_goals, c.run.stop.max_steps) for c in nexi.conditions} == {(10, 450)}
    assert all(not c.run.task.episodic and not c.run.task.pit for c in nexi.conditions)
