"""What the metrics read of the step and press logs, as arrays.

A 10,000-participant experiment has millions of step and press rows; as dicts they need
gigabytes. The metrics need far less of them: of the steps, each run's length, which steps
reached the water or the pit, and the median TD updates a step; of the presses (auto-repeats
left out), each one's value and the step on screen. ``RunLogs`` holds exactly that for every
run, and ``RunLogs.run`` gives one run's ``RunLog``.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

IntArray = NDArray[np.int64]
FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class RunLog:
    steps: int
    goal_steps: IntArray
    """Indices of the steps that reached the water, ascending."""
    pit_steps: IntArray
    td_updates_median: float
    press_values: FloatArray
    press_steps: IntArray

    @classmethod
    def of(
        cls,
        goals: Iterable[bool],
        pits: Iterable[bool],
        td_updates: Iterable[int],
        presses: Iterable[tuple[float, int]],
    ) -> RunLog:
        """From a run's whole step columns and its presses (value, step on screen)."""
        goal = np.fromiter(goals, dtype=bool)
        updates = np.fromiter(td_updates, dtype=np.float64)
        values_steps = list(presses)
        return cls(
            len(goal),
            np.flatnonzero(goal).astype(np.int64),
            np.flatnonzero(np.fromiter(pits, dtype=bool)).astype(np.int64),
            float(np.median(updates)) if len(updates) else 0.0,
            np.array([v for v, _ in values_steps], dtype=np.float64),
            np.array([s for _, s in values_steps], dtype=np.int64),
        )


def histogram_median(values: FloatArray, counts: IntArray) -> float:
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


def _spans(run_ids: IntArray) -> dict[int, tuple[int, int]]:
    """Where each run's rows are, in rows sorted by run."""
    if len(run_ids) == 0:
        return {}
    ids, starts, counts = np.unique(run_ids, return_index=True, return_counts=True)
    return {int(i): (int(s), int(s + c)) for i, s, c in zip(ids, starts, counts, strict=True)}


@dataclass
class RunLogs:
    """Every run's ``RunLog`` as columns: per run, its step count and median TD updates
    (``runs``); the goal and pit steps (``event_*``); the presses (``press_*``)."""

    run_ids: IntArray
    run_steps: IntArray
    run_td_medians: FloatArray
    event_runs: IntArray
    event_steps: IntArray
    event_is_goal: NDArray[np.bool_]
    press_runs: IntArray
    press_values: FloatArray
    press_steps: IntArray
    _runs: dict[int, int] = field(init=False, repr=False)
    _events: dict[int, tuple[int, int]] = field(init=False, repr=False)
    _presses: dict[int, tuple[int, int]] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self._runs = {int(r): i for i, r in enumerate(self.run_ids)}
        self._events = _spans(self.event_runs)
        self._presses = _spans(self.press_runs)

    def run(self, run_id: int) -> RunLog:
        i = self._runs.get(run_id)
        a, b = self._events.get(run_id, (0, 0))
        c, d = self._presses.get(run_id, (0, 0))
        steps, goals = self.event_steps[a:b], self.event_is_goal[a:b]
        return RunLog(
            0 if i is None else int(self.run_steps[i]),
            steps[goals],
            steps[~goals],
            0.0 if i is None else float(self.run_td_medians[i]),
            self.press_values[c:d],
            self.press_steps[c:d],
        )

    @classmethod
    def from_parts(
        cls,
        td_histogram: dict[str, Any],
        events: dict[str, Any],
        presses: dict[str, Any],
    ) -> RunLogs:
        """From columns of three queries, rows in any order: (run, TD updates, steps with
        that many) for every run's steps; (run, index, goal) for the steps that reached
        the water or the pit; (run, seq, value, step on screen) for the presses that are
        not auto-repeats."""
        runs = td_histogram["run_id"].astype(np.int64)
        ids = np.unique(runs)
        counts = td_histogram["count"].astype(np.int64)
        steps = np.zeros(len(ids), dtype=np.int64)
        medians = np.zeros(len(ids), dtype=np.float64)
        order = np.argsort(runs, kind="stable")
        spans = _spans(runs[order])
        values = td_histogram["td_updates"].astype(np.float64)[order]
        counts = counts[order]
        for k, run in enumerate(ids.tolist()):
            a, b = spans[run]
            steps[k] = counts[a:b].sum()
            medians[k] = histogram_median(values[a:b], counts[a:b])
        e = np.lexsort((events["index"], events["run_id"]))
        p = np.lexsort((presses["seq"], presses["run_id"]))
        return cls(
            ids,
            steps,
            medians,
            events["run_id"].astype(np.int64)[e],
            events["index"].astype(np.int64)[e],
            events["goal"].astype(bool)[e],
            presses["run_id"].astype(np.int64)[p],
            presses["value"].astype(np.float64)[p],
            presses["step_on_screen"].astype(np.int64)[p],
        )

    @classmethod
    def from_rows(cls, steps: list[dict[str, Any]], presses: list[dict[str, Any]]) -> RunLogs:
        histogram: dict[tuple[int, int], int] = {}
        for s in steps:
            key = (int(s["run_id"]), int(s.get("td_updates") or 0))
            histogram[key] = histogram.get(key, 0) + 1
        events = [s for s in steps if s["goal"] or s["pit"]]
        kept = [f for f in presses if not f.get("auto_repeat")]

        def column(rows: Iterable[Any], kind: Any) -> NDArray[Any]:
            return np.array(list(rows), dtype=kind)

        return cls.from_parts(
            {
                "run_id": column((r for r, _ in histogram), np.int64),
                "td_updates": column((u for _, u in histogram), np.float64),
                "count": column(histogram.values(), np.int64),
            },
            {
                "run_id": column((s["run_id"] for s in events), np.int64),
                "index": column((s["index"] for s in events), np.int64),
                "goal": column((bool(s["goal"]) for s in events), bool),
            },
            {
                "run_id": column((f["run_id"] for f in kept), np.int64),
                "seq": column((f.get("seq", 0) for f in kept), np.int64),
                "value": column((f["value"] for f in kept), np.float64),
                "step_on_screen": column((f["step_on_screen"] for f in kept), np.int64),
            },
        )
