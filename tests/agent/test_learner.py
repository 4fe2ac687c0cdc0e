"""The learner is pure and replayable: same config + seed + events ⇒ bit-identical run."""

from __future__ import annotations

import json

import numpy as np
import pytest

from agent.config import DelayConfig, LearnerConfig
from agent.events import Press, Shown
from agent.gridworld import Task, TaskSpec, make_task
from agent.learner import Learner

from .event_streams import ActionDue, drive, event_from_dict, event_to_dict, replay

CONFIGS = {
    "vi-cont": (TaskSpec(), LearnerConfig(algorithm="vi", gamma=0.99)),
    "vi-epis-pit": (TaskSpec(episodic=True, pit=True), LearnerConfig(algorithm="vi", gamma=0.9)),
    "tamer": (TaskSpec(episodic=True), LearnerConfig(algorithm="vi", gamma=0.0, rbf_width="paper")),
    "avi-cont": (TaskSpec(), LearnerConfig(algorithm="avi", gamma=0.99)),
    "avi-epis-small-budget": (
        TaskSpec(episodic=True),
        LearnerConfig(algorithm="avi", gamma=0.99, avi_trajectories_per_step=8),
    ),
    "avi-stored-update-budget": (
        TaskSpec(),
        LearnerConfig(
            algorithm="avi",
            gamma=0.99,
            ucb_constant="paper",
            avi_trajectories_per_step=None,
            avi_updates_per_step=300,
        ),
    ),
    "avi-gamma-1": (TaskSpec(), LearnerConfig(algorithm="avi", gamma=1.0)),
    "rvi-cont": (TaskSpec(), LearnerConfig(algorithm="rvi")),
    "vi-gamma-delay": (TaskSpec(), LearnerConfig(gamma=1.0, delay=DelayConfig(name="gamma"))),
}


def same_state(a: Learner, b: Learner) -> None:
    assert a.model.to_dict() == b.model.to_dict()
    np.testing.assert_array_equal(a.state_values(), b.state_values())
    np.testing.assert_array_equal(a.action_value_table(), b.action_value_table())
    assert a.reward_updates == b.reward_updates
    assert a.td_updates_total == b.td_updates_total
    assert a.rng.bit_generator.state == b.rng.bit_generator.state


@pytest.mark.parametrize("name", sorted(CONFIGS))
def test_replaying_the_logged_events_reproduces_the_run_exactly(name: str) -> None:
    spec, config = CONFIGS[name]
    task = make_task(spec)
    live = Learner(task, config, seed=11)
    events, logged = drive(live, task, steps=450, seed=5)
    logged_as_json = json.loads(json.dumps([event_to_dict(e) for e in events]))
    replayed, transcript = replay(task, config, 11, [event_from_dict(d) for d in logged_as_json])
    assert transcript.decisions == logged.decisions
    assert transcript.finished == logged.finished
    same_state(live, replayed)
    assert live.reward_updates == 450  # every finished step is an update, label 0 included


@pytest.mark.parametrize("name", sorted(CONFIGS))
def test_restore_then_continue_equals_never_stopped(name: str) -> None:
    spec, config = CONFIGS[name]
    task = make_task(spec)
    events, _ = drive(Learner(task, config, seed=3), task, steps=200, seed=9)
    cut = len(events) // 2
    whole, whole_out = replay(task, config, 3, events)
    first, first_out = replay(task, config, 3, events[:cut])
    restored = Learner.restore(json.loads(json.dumps(first.snapshot())))
    _, rest_out = replay(task, config, 3, events[cut:], learner=restored)
    assert first_out.decisions + rest_out.decisions == whole_out.decisions
    assert first_out.finished + rest_out.finished == whole_out.finished
    same_state(whole, restored)


def test_different_seeds_break_ties_differently(loop_maze: Task) -> None:
    first_actions = {
        tuple(
            Learner(loop_maze, LearnerConfig(), seed).act(loop_maze.start, 0.0).action
            for _ in range(1)
        )
        for seed in range(20)
    }
    assert len(first_actions) > 1  # Ĥ = 0 at the start: all four actions tie


def test_feedback_changes_the_next_choice(loop_maze: Task) -> None:
    learner = Learner(loop_maze, LearnerConfig(gamma=0.0), seed=0)
    s = loop_maze.start
    d = learner.act(s, 0.0)
    learner.step_shown(0, 0.0)
    learner.press(1, -1.0, 0.5, 0)  # punish step 0's action
    learner.act(loop_maze.position_after(s, d.action), 0.8)
    learner.step_shown(1, 0.8)
    learner.act(s, 1.3)  # step 0 finished (0.8 + 0.4 ≤ 1.3): its label was -1
    assert learner.reward_table()[s, d.action] < 0
    assert d.action not in learner.greedy_actions(s)


def test_step_finishing_waits_for_participant_clock(loop_maze: Task) -> None:
    learner = Learner(loop_maze, LearnerConfig(), seed=0)
    learner.act(loop_maze.start, 0.0)
    learner.step_shown(0, 0.0)
    d = learner.act(loop_maze.start, 0.8)
    assert d.finished == ()
    learner.step_shown(1, 0.8)
    assert learner.act(loop_maze.start, None).finished == ()  # clock 0.8 < 0.8 + 0.4
    assert [f.step for f in learner.act(loop_maze.start, 1.25).finished] == [0]


def test_end_of_run_finishes_every_pending_step(loop_maze: Task) -> None:
    learner = Learner(loop_maze, LearnerConfig(), seed=0)
    for k in range(3):
        learner.act(loop_maze.start, 0.8 * k)
        learner.step_shown(k, 0.8 * k)
    finished = learner.finish(2.4)
    assert [f.step for f in finished] == [1, 2]
    assert learner.reward_updates == 3


def test_event_dicts_round_trip_and_unknown_kinds_are_refused() -> None:
    for event in (Shown(1, 2.0), Press(3, -1.0, 2.5, 1), ActionDue(4, None)):
        assert event_from_dict(event_to_dict(event)) == event
    with pytest.raises(ValueError):
        event_from_dict({"kind": "teleport"})


def test_config_round_trip_and_validation() -> None:
    config = LearnerConfig(algorithm="avi", ucb_constant=3.5, delay=DelayConfig(name="gamma"))
    assert LearnerConfig.from_dict(json.loads(json.dumps(config.to_dict()))) == config
    with pytest.raises(ValueError):
        LearnerConfig(algorithm="dqn")  # type: ignore[arg-type]
    with pytest.raises(ValueError):
        LearnerConfig(gamma=1.5)
    with pytest.raises(ValueError):
        LearnerConfig.from_dict({"algorithm": "vi", "warp": 9})


@pytest.mark.parametrize("name", ["avi-cont", "avi-stored-update-budget", "vi-cont"])
def test_planning_left_pending_while_presses_arrive_equals_planning_at_once(name: str) -> None:
    """The live driver plans on a thread: the step is decided, presses and "shown" reports
    reach the learner while its planning runs, then the plan completes. The outcome must be
    the one the replay computes by planning at once."""
    spec, config = CONFIGS[name]
    task = make_task(spec)
    events, _ = drive(Learner(task, config, seed=2), task, steps=300, seed=4)
    at_once, logged = replay(task, config, 2, events)
    deferred = Learner(task, config, seed=2)
    decisions = []
    for event in events:
        if isinstance(event, ActionDue):
            if deferred.pending_plan is not None:
                deferred.run_pending_plan()  # ran on its thread while the step was on screen
            decisions.append(deferred.act(event.state, event.now, plan=False))
        elif isinstance(event, Shown):
            deferred.step_shown(event.step, event.time)
        elif isinstance(event, Press):
            deferred.press(event.seq, event.value, event.time, event.step_on_screen)
        else:
            deferred.run_pending_plan()
            deferred.finish(event.time)
    assert [d.action for d in decisions] == [d.action for d in logged.decisions]
    same_state(at_once, deferred)


def test_a_pending_plan_must_run_before_the_learner_is_asked_anything_else(
    loop_maze: Task,
) -> None:
    learner = Learner(loop_maze, LearnerConfig(algorithm="avi"), seed=1)
    learner.act(loop_maze.start, 0.0, plan=False)
    learner.press(1, 1.0, 0.5, 0)  # presses may arrive meanwhile
    for ask in (
        lambda: learner.act(loop_maze.start, 0.8),
        lambda: learner.finish(1.0),
        learner.snapshot,
    ):
        with pytest.raises(RuntimeError):
            ask()
    assert learner.run_pending_plan() == 40 * 1000
    learner.snapshot()


def test_a_stored_update_budget_is_read_as_what_it_was() -> None:
    stored = LearnerConfig().to_dict()
    del stored["avi_trajectories_per_step"]  # the configuration as schema 0003 stored it
    stored.update(algorithm="avi", avi_updates_per_step=1000, ucb_constant="paper")
    config = LearnerConfig.from_dict(stored)
    assert config.avi_updates_per_step == 1000 and config.avi_trajectories_per_step is None
    assert LearnerConfig.from_dict(config.to_dict()) == config
    assert LearnerConfig().avi_trajectories_per_step == 1000
    with pytest.raises(ValueError):
        LearnerConfig(avi_updates_per_step=1000)  # both budgets
    with pytest.raises(ValueError):
        LearnerConfig(avi_trajectories_per_step=None)  # neither
