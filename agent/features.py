"""Gaussian radial-basis features of the reward model Ĥ.

One RBF is centred on every cell of the map's rectangle (36 on Loop-Maze, '#' cells
included), plus one constant bias feature. Coordinates are normalised to [0, 1] by
``(width - 1)`` and ``(height - 1)``, as in the authors' code, and an activation is
``exp(-0.5 * d² / width)``.

Two widths are offered (``docs/references.md``):

* ``"code"`` (default): width = 0.05 / 5 = 0.01 in normalised units, the value of the
  authors' study code that produced the published results; an adjacent cell's activation is
  e^-2 ≈ 0.135, so learning generalises slightly between neighbours.
* ``"paper"``: σ² = 0.05 with 1 the distance between adjacent centres (001, footnote 10),
  i.e. width = 0.05 / 25 = 0.002 in normalised units; an adjacent cell's activation is
  e^-10 ≈ 4.5e-5, so each cell is learned almost on its own.

And two exponentials (``RbfExp``):

* ``"fast"`` (default): what the released code computed. ``FeatGen_RBFs.java:51`` sets
  ``approxFeats = true`` and line 201 calls the class's own ``exp`` (lines 488–495),
  Schraudolph's approximation (*A Fast, Compact Approximation of the Exponential Function*,
  Neural Computation 11(4), 1999): the bits of ``(long)(1512775·x + 1072632447) << 32`` read
  as a double. A cell's own activation is 0.97101 and an adjacent one 0.13208 (exact:
  1 and 0.13534). The distance is computed in the code's own order of operations (raw
  coordinates minus raw centres, times 1/(side − 1), squared and summed), because the
  approximation truncates: a last-bit difference in its argument can move the result by
  one part in 2^20.
* ``"exact"``: the Gaussians the papers describe (``np.exp``).
"""

from __future__ import annotations

from typing import Literal, get_args

import numpy as np
import numpy.typing as npt

from agent.gridworld import Cell, Task

RbfWidth = Literal["code", "paper"]
RbfExp = Literal["fast", "exact"]
RBF_EXPS: tuple[str, ...] = get_args(RbfExp)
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


def schraudolph_exp(x: FloatArray) -> FloatArray:
    """The released code's ``FeatGen_RBFs.exp``, element by element: 0 below −709, the
    largest double above 709, else the double whose high 32 bits are
    ``trunc(1512775·x + 1072632447)`` and whose low 32 bits are 0."""
    inside = np.clip(x, -709.0, 709.0)  # outside, the result is one of the two constants
    high = np.trunc(1512775.0 * inside + 1072632447.0).astype(np.int64)
    approx: FloatArray = (high << 32).view(np.float64)
    return np.where(x < -709.0, 0.0, np.where(x > 709.0, np.finfo(np.float64).max, approx))


def _exact_rbf(task: Task, w: float) -> FloatArray:
    grid = task.grid
    centres = np.array(
        [_normalised(c, grid.width, grid.height) for c in rbf_centres(grid.width, grid.height)]
    )
    points = np.array([_normalised(c, grid.width, grid.height) for c in task.cells])
    sq_dist = ((points[:, None, :] - centres[None, :, :]) ** 2).sum(axis=2)
    rbf: FloatArray = np.exp(-0.5 * sq_dist / w)
    return rbf


def _fast_rbf(task: Task, w: float) -> FloatArray:
    """The code's arithmetic (``FeatGen_RBFs.java``: ``recurseForRBFMeans``,
    ``getSqrdEucDist``, ``fillWithStateFeats``), then its exponential."""
    grid = task.grid
    sides = np.array([max(grid.width - 1, 1), max(grid.height - 1, 1)], dtype=np.float64)
    centres = np.array(rbf_centres(grid.width, grid.height), dtype=np.float64)
    raw_centres = sides * (centres / sides) + 0.0  # the code keeps centres unnormalised
    points = np.array(task.cells, dtype=np.float64)
    scaled = (points[:, None, :] - raw_centres[None, :, :]) * (1.0 / sides)
    sq_dist = scaled[:, :, 0] * scaled[:, :, 0] + scaled[:, :, 1] * scaled[:, :, 1]
    return schraudolph_exp((-0.5 * sq_dist) / w)


def state_features(
    task: Task,
    width: RbfWidth | float = "code",
    bias: float = BIAS_FEATURE,
    exp: RbfExp = "fast",
) -> FloatArray:
    """Feature matrix Φ, one row per state: RBF activations then the bias feature."""
    w = rbf_width_value(width)
    if exp not in RBF_EXPS:
        raise ValueError(f"unknown exponential {exp!r}; use one of {RBF_EXPS}")
    rbf = _fast_rbf(task, w) if exp == "fast" else _exact_rbf(task, w)
    return np.hstack([rbf, np.full((len(task.cells), 1), bias)])
