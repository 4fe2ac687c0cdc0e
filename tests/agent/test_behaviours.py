"""Target behaviours: read from their text with every problem and where, agreement with a
policy against hand-computed shares, and simulated trainers who judge only what the
behaviour judges."""

from __future__ import annotations

from importlib import resources

import numpy as np
import pytest

from agent.behaviours import TargetBehaviour, agreement, parse_behaviour
from agent.gridworld import (
    DOWN,
    LEFT,
    RIGHT,
    UP,
    MapFormatError,
    TaskSpec,
    load_map,
    make_task,
    optimal_actions,
    parse_map,
    wanted_actions,
)
from agent.trainers import SeenStep, SimulatedTrainer, TrainerProfile

LOOP_MAZE = resources.files("agent").joinpath("maps", "loop_maze.txt").read_text()
CORRIDOR = "+---+---+---+\n| S   .   G |\n+   +   +   +\n| .   .   . |\n+---+---+---+\n"


def test_arrows_are_the_wanted_moves_and_other_symbols_are_not_judged() -> None:
    grid = parse_map(CORRIDOR, "corridor")
    text = "+---+---+---+\n| >   >   G |\n+   +   +   +\n| ^   .   ^ |\n+---+---+---+\n"
    behaviour = parse_behaviour(text, grid, "right", "Go right.")
    assert behaviour.wanted == (((0, 0), RIGHT), ((1, 0), RIGHT), ((0, 1), UP), ((2, 1), UP))
    assert TargetBehaviour.from_dict(behaviour.to_dict()) == behaviour


def problems(text: str, description: str = "Teach it.") -> list[str]:
    with pytest.raises(MapFormatError) as refused:
        parse_behaviour(text, load_map("loop_maze"), "b", description)
    return [str(p) for p in refused.value.problems]


def test_a_behaviour_is_refused_with_what_is_wrong_and_where() -> None:
    loop = LOOP_MAZE.splitlines()
    on_a_wall = list(loop)
    on_a_wall[3] = on_a_wall[3][:6] + "^" + on_a_wall[3][7:]  # (1, 1) is '#'
    assert problems("\n".join(on_a_wall)) == [
        "line 4, column 7: an arrow on (1, 1), which is not a cell"
    ]
    assert problems("+---+\n") == [
        "1 lines where the map has 13: write the behaviour on a copy of the map"
    ]
    assert problems("\n".join(loop)) == ["no arrow: mark the move wanted in a cell with ^ v < or >"]
    with_arrow = list(loop)
    with_arrow[1] = with_arrow[1][:2] + ">" + with_arrow[1][3:]
    assert problems("\n".join(with_arrow), description=" ") == [
        "say in a sentence what participants teach"
    ]


def test_agreement_counts_wanted_moves_and_shares_ties() -> None:
    behaviour = TargetBehaviour("b", "d", (((0, 0), RIGHT), ((1, 0), DOWN), ((2, 0), LEFT)))
    greedy = {(0, 0): [RIGHT], (1, 0): [DOWN, UP], (2, 0): [UP]}
    # 1 + 1/2 + 0 over 3 cells
    assert agreement(behaviour, greedy.__getitem__) == pytest.approx(0.5)


def test_trainers_want_the_behaviours_moves_and_say_nothing_elsewhere() -> None:
    spec = TaskSpec()
    assert wanted_actions(make_task(spec)) == optimal_actions(make_task(spec))
    behaviour = TargetBehaviour("left", "Go left.", (((4, 0), LEFT),))
    task = make_task(TaskSpec(behaviour=behaviour))
    wanted = wanted_actions(task)
    assert wanted[task.state_of((4, 0))] == [LEFT]
    assert wanted[task.state_of((3, 0))] is None
    sure = TrainerProfile(
        "sure", react_probability=1.0, reward_optimal=1.0, punish_suboptimal=1.0, positive_bias=0.0,
        mistake_rate=0.0, burst_probability=0.0, celebration_presses=3,
    )  # fmt: skip
    trainer = SimulatedTrainer(task, sure, np.random.default_rng(0))
    assert [v for _, v in trainer.react(SeenStep(0, (4, 0), (3, 0), LEFT, False, False), 0.0)] == [
        1.0
    ]
    assert [v for _, v in trainer.react(SeenStep(1, (4, 0), (4, 0), UP, False, False), 0.0)] == [
        -1.0
    ]
    assert trainer.react(SeenStep(2, (3, 0), (2, 0), LEFT, False, False), 0.0) == []
    # the water is not what is taught: no celebration
    assert trainer.react(SeenStep(3, (5, 1), (5, 0), UP, True, False), 0.0) == []
