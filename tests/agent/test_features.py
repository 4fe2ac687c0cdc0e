from __future__ import annotations

import math
import struct
import sys

import numpy as np
import pytest

from agent.features import BIAS_FEATURE, rbf_centres, state_features
from agent.gridworld import Task


def column(cell: tuple[int, int]) -> int:
    return rbf_centres(6, 6).index(cell)


@pytest.mark.parametrize(
    ("width", "adjacent", "diagonal", "two_away"),
    [
        ("code", math.exp(-2), math.exp(-4), math.exp(-8)),
        ("paper", math.exp(-10), math.exp(-20), math.exp(-40)),
    ],
)
def test_exact_rbf_activations_match_closed_form(
    loop_maze: Task, width: str, adjacent: float, diagonal: float, two_away: float
) -> None:
    phi = state_features(loop_maze, width, exp="exact")  # type: ignore[arg-type]
    row = phi[loop_maze.state_of((2, 3))]
    assert row[column((2, 3))] == pytest.approx(1.0)
    assert row[column((3, 3))] == pytest.approx(adjacent, rel=1e-12)
    assert row[column((2, 2))] == pytest.approx(adjacent, rel=1e-12)
    assert row[column((3, 4))] == pytest.approx(diagonal, rel=1e-12)
    assert row[column((4, 3))] == pytest.approx(two_away, rel=1e-12)
    assert row[column((1, 3))] == pytest.approx(adjacent, rel=1e-12)  # '#' cells have centres too


def test_one_rbf_per_cell_of_the_grid_plus_bias(loop_maze: Task) -> None:
    phi = state_features(loop_maze)
    assert phi.shape == (30, 37)
    assert (phi[:, -1] == BIAS_FEATURE).all()


def test_bad_width_is_refused(loop_maze: Task) -> None:
    with pytest.raises(ValueError):
        state_features(loop_maze, "wide")  # type: ignore[arg-type]
    with pytest.raises(ValueError):
        state_features(loop_maze, -1.0)


def test_the_fast_exponential_by_hand() -> None:
    """exp(0): the high word 1072632447 = 0x3FEF127F, i.e. 0.97100782...; beyond ±709 the
    code's two constants, with no overflow on the way."""
    from agent.features import schraudolph_exp

    values = schraudolph_exp(np.array([0.0, -800.0, -1e300, 800.0]))
    assert values[0] == struct.unpack(">d", bytes.fromhex("3fef127f00000000"))[0]
    assert values.tolist()[1:] == [0.0, 0.0, sys.float_info.max]
