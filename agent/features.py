"""Gaussian radial-basis features of the reward model Ĥ.

One RBF is centred on every cell of the map's rectangle (36 on Loop-Maze, '#' cells
included), plus one constant bias feature. Coordinates are normalised to [0, 1] by
``(width - 1)`` and ``(height - 1)``, as in the authors' code, and an activation is
``exp(-0.5 * d² / width)``.

Two widths are offered (reference.md):

* ``"code"`` (default): width = 0.05 / 5 = 0.01 in normalised units, the value of the
  authors' study code that produced the published results; an adjacent cell's activation is
  e^-2 ≈ 0.135, so learning generalises slightly between neighbours.
* ``"paper"``: σ² = 0.05 with 1 the distance between adjacent centres (001, footnote 10),
  i.e. width = 0.05 / 25 = 0.002 in normalised units; an adjacent cell's activation is
  e^-10 ≈ 4.5e-5, so each cell is learned almost on its own.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
import numpy.typing as npt

from agent.gridworld import Cell, Task

RbfWidth = Literal["code", "paper"]
FloatArray = npt.NDArray[np.float64]

RBF_WIDTHS: dict[str, float] = {"code": 0.01, "paper": 0.002}
BIAS_FEATURE = 0.1


def rbf_width_value(width: RbfWidth | float) -> float:
    if isinstance(width, str):
        if width not in RBF_WIDTHS:
            raise ValueError(f"unknown RBF width {width!r}; use 'code', 'paper' or a number")
        return RBF_WIDTHS[width]
    if width <= 0:
        raise ValueError("RBF width must be positive")
    return float(width)


def rbf_centres(width: int, height: int) -> list[Cell]:
    """Every cell of the rectangle, row by row (the order of the features)."""
    return [(x, y) for y in range(height) for x in range(width)]


def _normalised(cell: Cell, width: int, height: int) -> tuple[float, float]:
    return (cell[0] / max(width - 1, 1), cell[1] / max(height - 1, 1))


def state_features(
    task: Task, width: RbfWidth | float = "code", bias: float = BIAS_FEATURE
) -> FloatArray:
    """Feature matrix Φ, one row per state: RBF activations then the bias feature."""
    w = rbf_width_value(width)
    grid = task.grid
    centres = np.array(
        [_normalised(c, grid.width, grid.height) for c in rbf_centres(grid.width, grid.height)]
    )
    points = np.array([_normalised(c, grid.width, grid.height) for c in task.cells])
    sq_dist = ((points[:, None, :] - centres[None, :, :]) ** 2).sum(axis=2)
    rbf = np.exp(-0.5 * sq_dist / w)
    return np.hstack([rbf, np.full((len(task.cells), 1), bias)])
