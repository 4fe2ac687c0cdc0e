"""What the metrics read of the step and press logs, one small record per run.

A 10,000-participant experiment has millions of step and press rows; as dicts they need
gigabytes. The metrics need far less: of the steps, each run's length, which steps reached
the water or the pit, and the median TD updates a step; of the presses (auto-repeats left
out), how many there were and the steps on screen of the positive and of the negative ones.
The database computes exactly that per run (``analysis.data``); ``RunLogs.from_rows`` does
the same from rows (an export, or hand-made logs).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

IntArray = NDArray[np.int64]


def int_array(values: Iterable[int]) -> IntArray:
    return np.array(sorted(values), dtype=np.int64)


@dataclass(frozen=True)
class RunLog:
    steps: int
    goal_steps: IntArray
    """Indices of the steps that reached the water, ascending."""
    pit_steps: IntArray
    td_updates_median: float
    presses: int
    """Presses that were not auto-repeats."""
    positive_steps: IntArray
    """The step on screen of each positive press (ascending), auto-repeats left out."""
    negative_steps: IntArray

    @classmethod
    def of(
        cls,
        goals: Iterable[bool],
        pits: Iterable[bool],
        td_updates: Iterable[int],
        presses: Iterable[tuple[float, int]],
    ) -> RunLog:
        """From a run's whole step columns and its presses (value, step on screen)."""
        goal = list(goals)
        updates = list(td_updates)
        pressed = list(presses)
        return cls(
            len(goal),
            int_array(i for i, g in enumerate(goal) if g),
            int_array(i for i, p in enumerate(pits) if p),
            float(np.median(updates)) if updates else 0.0,
            len(pressed),
            int_array(s for v, s in pressed if v > 0),
            int_array(s for v, s in pressed if v < 0),
        )


EMPTY = RunLog(0, int_array(()), int_array(()), 0.0, 0, int_array(()), int_array(()))


def histogram_median(values: NDArray[np.float64], counts: IntArray) -> float:
    """The median (as ``numpy.median``: the mean of the two middle values of an even count)
    of a sample given as distinct values and how often each occurs."""
    if counts.sum() == 0:
        return 0.0
    order = np.argsort(values)
    values, cumulative = values[order], np.cumsum(counts[order])
    n = int(cumulative[-1])
    low = values[np.searchsorted(cumulative, (n - 1) // 2 + 1)]
    high = values[np.searchsorted(cumulative, n // 2 + 1)]
    return float((low + high) / 2)


@dataclass
class RunLogs:
    logs: dict[int, RunLog] = field(default_factory=dict)

    def run(self, run_id: int) -> RunLog:
        return self.logs.get(run_id, EMPTY)

    @classmethod
    def from_rows(cls, steps: list[dict[str, Any]], presses: list[dict[str, Any]]) -> RunLogs:
        by_run: dict[int, list[dict[str, Any]]] = {}
        for s in steps:
            by_run.setdefault(int(s["run_id"]), []).append(s)
        pressed: dict[int, list[tuple[float, int]]] = {}
        for f in presses:
            if not f.get("auto_repeat"):
                pressed.setdefault(int(f["run_id"]), []).append(
                    (float(f["value"]), int(f["step_on_screen"]))
                )
        logs = {}
        for run in by_run.keys() | pressed.keys():
            rows = sorted(by_run.get(run, []), key=lambda s: int(s["index"]))
            logs[run] = RunLog.of(
                (bool(s["goal"]) for s in rows),
                (bool(s["pit"]) for s in rows),
                (int(s.get("td_updates") or 0) for s in rows),
                pressed.get(run, []),
            )
        return cls(logs)
