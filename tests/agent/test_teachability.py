"""aVI-TAMER can be taught: with a trainer who rewards every shortest-path move and punishes
every other move, pressing inside the credit window, aVI-cont reaches the water again and
again at the default budget in both experiments that ran it, for several seeds. The paper's
literal settings (UCB constant 1, 25 trajectories, i.e. 1,000 TD updates) do worse with the
same trainer. A test of capability, not of a number to tune to."""

from __future__ import annotations

from dataclasses import replace

import pytest

from agent.engine import LearnerEngine, RunSpec
from agent.gridworld import ACTIONS
from agent.presets import get_preset
from agent.timing import STEP_S, seconds_to_next_step
from tests.agent.ideal_trainer import REACTION_S, goals_with_an_ideal_trainer

"""A press 0.6 s after a step is drawn credits the moments 0.2–0.45 s after it (the delay is
Uniform(0.15, 0.40)), all inside the step's 0.8 s on screen: exactly the step reacted to."""
SEEDS = (1, 2, 3, 4)


def avi_cont(preset: str, credit: str = "full") -> RunSpec:
    """aVI-cont of a preset. With ``full`` credit by default: these tests are about the
    planner's budget, and the released code's continuing agent loses a press made within a
    step period of a move into the water or the pit, this trainer's every answer to it
    (``test_as_run_credit_loses_the_ideal_trainers_punishment_of_the_pit``)."""
    (condition,) = [c for c in get_preset(preset).conditions if c.name == "aVI-cont"]
    learner = replace(condition.run.learner, episode_end_credit=credit)  # type: ignore[arg-type]
    return replace(condition.run, learner=learner)


def papers_literal(spec: RunSpec) -> RunSpec:
    return replace(
        spec, learner=replace(spec.learner, ucb_constant="paper", avi_trajectories_per_step=25)
    )


@pytest.mark.slow
@pytest.mark.parametrize("preset", ["local-bias", "failure-state"])
def test_avi_cont_learns_the_task_at_the_default_budget(preset: str) -> None:
    spec = avi_cont(preset)
    assert spec.learner.avi_trajectories_per_step == 1000
    assert spec.learner.ucb_constant == "code"
    default = [goals_with_an_ideal_trainer(spec, seed) for seed in SEEDS]
    literal = [goals_with_an_ideal_trainer(papers_literal(spec), seed) for seed in SEEDS]
    assert all(goals >= 10 for goals in default), default
    assert sum(goals >= 10 for goals in literal) < len(SEEDS), literal
    assert sum(literal) < sum(default), (literal, default)


def test_as_run_credit_loses_the_ideal_trainers_punishment_of_the_pit() -> None:
    """The failure-state agents are continuing: as the released code ran them, a trainer who
    punishes the move into the pit 0.6 s after it teaches the agent nothing of it (the
    move's label is 0); with full credit it is −1."""
    labels = {}
    for credit in ("as-run", "full"):
        learner = LearnerEngine(avi_cont("failure-state", credit), 1).learner
        task = learner.task
        above_pit, down = task.state_of((3, 3)), ACTIONS.index("down")
        assert task.env_next[above_pit, down] == task.pit
        learner.act(above_pit, 10.0, forced=down)
        learner.step_shown(0, 10.0)
        learner.press(1, -1.0, 10.0 + REACTION_S, 0)
        after_pit = 10.0 + seconds_to_next_step(True)
        learner.act(task.start, after_pit, forced=0)
        learner.step_shown(1, after_pit)
        into_pit = learner.finish(after_pit + STEP_S)[0]
        labels[credit] = (into_pit.step, into_pit.label)
    assert labels == {"as-run": (0, 0.0), "full": (0, pytest.approx(-1.0))}
