"""The whole analysis of one experiment, as plain data (what ``results.json`` holds)."""

from __future__ import annotations

import itertools
import math
from collections import Counter
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from typing import Any, Generic, TypeVar

import numpy as np
import orjson

from agent.gridworld import TaskSpec
from agent.posttraining import (
    TrainedAgent,
    blocked_path_setting,
    blocked_path_test,
    has_positive_circuit,
    off_path_cells,
    off_path_test,
    task_of,
)
from agent.presets import AnalysisWindow
from analysis.behaviour import AgreementCurve, RunAgreement, agreement_by_step, agreement_curve
from analysis.curves import GoalsCurve, goals_curve
from analysis.data import Tables
from analysis.heatmaps import HeatMap, heat_map
from analysis.labels import MWU_EPISODES_FINISHED, MWU_TIME_TO_GOAL, fisher_success
from analysis.metrics import (
    SUCCESS_LEVELS,
    ParticipantMetrics,
    participant_metrics,
    window_for,
)
from analysis.stats import TestResult, fisher_exact, holm, mann_whitney, spearman
from analysis.survival import SurvivalCurve, kaplan_meier, logrank
from kermitbot.simulation.batch import parallel_imap

T = TypeVar("T")
FAMILIES = (
    "A family is one named test over all the experiment's pairs of conditions (e.g. every "
    "Fisher Success (10) comparison), the Spearman Success tests of all conditions, or the "
    "four Spearman tests of discount factor against ratio; Holm's step-down adjustment is "
    "applied within each family, over the tests that could be computed."
)
Progress = Callable[[Iterable[T], str], Iterable[T]]
HEAT_MAPS = 4


def no_progress(items: Iterable[T], _: str) -> Iterable[T]:
    return items


class Counted(Generic[T]):
    """An iterator that knows its length in advance (for a progress bar's total)."""

    def __init__(self, items: Iterator[T], length: int) -> None:
        self.items = items
        self.length = length

    def __iter__(self) -> Iterator[T]:
        return self.items

    def __len__(self) -> int:
        return self.length


@dataclass
class Analysis:
    experiment: dict[str, Any]
    window: AnalysisWindow
    include_simulated: bool
    conditions: list[dict[str, Any]]
    participants: list[ParticipantMetrics]
    summary: dict[str, dict[str, Any]]
    tests: list[TestResult]
    post_training: dict[str, dict[str, Any]]
    heat_maps: list[HeatMap] = field(default_factory=list)
    heat_map_note: str | None = None
    """Why fewer than ``HEAT_MAPS`` heat maps were drawn."""
    additional_tests: list[TestResult] = field(default_factory=list)
    """Tests beside the papers' (the log-rank test of time to first goal)."""
    survival: list[SurvivalCurve] = field(default_factory=list)
    learning_curves: list[GoalsCurve] = field(default_factory=list)
    behaviour: list[AgreementCurve] = field(default_factory=list)
    """Agreement with the target behaviour over training (an experiment that teaches one)."""

    def analysed(self, condition: str | None = None) -> list[ParticipantMetrics]:
        return [
            m
            for m in self.participants
            if m.excluded is None and (condition is None or m.condition == condition)
        ]


def time_to_goal_summary(analysed: list[ParticipantMetrics]) -> dict[str, Any]:
    """Steps to the first goal among the agents that reached it (000 reports these: e.g. VI-cont
    mean 93.45, median 70), and how many runs never did (censored at the window's end; the
    Mann–Whitney test ranks them last)."""
    reached = [float(m.time_to_first_goal or 0) for m in analysed if m.reached_goal]
    return {
        "reached": len(reached),
        "censored": len(analysed) - len(reached),
        "mean": float(np.mean(reached)) if reached else None,
        "median": float(np.median(reached)) if reached else None,
    }


def summarise(
    conditions: list[dict[str, Any]], metrics: list[ParticipantMetrics]
) -> dict[str, dict[str, Any]]:
    summary: dict[str, dict[str, Any]] = {}
    for c in conditions:
        enrolled = [m for m in metrics if m.condition == c["name"]]
        analysed = [m for m in enrolled if m.excluded is None]
        summary[c["name"]] = {
            "algorithm": c["algorithm"],
            "gamma": c["gamma"],
            "episodic": c["episodic"],
            "pit": c["pit"],
            "target": c["target_participants"],
            "enrolled": len(enrolled),
            "excluded": dict(Counter(m.excluded for m in enrolled if m.excluded)),
            "analysed": len(analysed),
            "success": {
                level: sum(m.success == level for m in analysed) for level in SUCCESS_LEVELS
            },
            "time_to_first_goal": time_to_goal_summary(analysed),
        }
    unassigned = [m for m in metrics if m.condition is None]
    if unassigned:
        summary["(not assigned)"] = {
            "enrolled": len(unassigned),
            "excluded": dict(Counter(m.excluded for m in unassigned if m.excluded)),
            "analysed": 0,
        }
    return summary


def pairwise_tests(
    names: list[str], groups: dict[str, list[ParticipantMetrics]], window: AnalysisWindow
) -> list[TestResult]:
    tests: list[TestResult] = []
    for a, b in itertools.combinations(names, 2):
        x, y = groups[a], groups[b]
        full = (sum(m.success == "full" for m in x), sum(m.success == "full" for m in y))
        tests.append(fisher_exact(fisher_success(window.threshold), (a, b), full, (len(x), len(y))))
        for other in window.also:
            hits = tuple(
                sum(other.goals_within(m.goal_steps) >= other.threshold for m in group)
                for group in (x, y)
            )
            tests.append(
                fisher_exact(other.success_test(), (a, b), (hits[0], hits[1]), (len(x), len(y)))
            )
        tests.append(
            mann_whitney(
                MWU_EPISODES_FINISHED,
                (a, b),
                [m.episodes_finished for m in x],
                [m.episodes_finished for m in y],
                True,
            )
        )
        tests.append(
            mann_whitney(
                MWU_TIME_TO_GOAL,
                (a, b),
                [float(m.time_to_first_goal or 0) for m in x],
                [float(m.time_to_first_goal or 0) for m in y],
                False,
            )
        )
        xr = [m for m in x if m.had_optimal_episode]
        yr = [m for m in y if m.had_optimal_episode]
        tests.append(
            fisher_exact(
                "Fisher Relapse",
                (a, b),
                (sum(m.relapsed for m in xr), sum(m.relapsed for m in yr)),
                (len(xr), len(yr)),
                higher_is_better=False,
            )
        )
    return tests


def gamma_tests(
    conditions: list[dict[str, Any]], analysed: list[ParticipantMetrics], window: AnalysisWindow
) -> list[TestResult]:
    """Spearman between γ and the feedback ratio, when conditions differ only in γ: all
    trainers, and the preset's subset (``AnalysisWindow.ratio_trainers``)."""
    if (
        len({(c["algorithm"], c["episodic"], c["pit"]) for c in conditions}) != 1
        or len({c["gamma"] for c in conditions}) < 3
    ):
        return []
    tests = []
    for label, subset in (
        ("all trainers", analysed),
        (
            f"{window.ratio_trainers} trainers",
            [
                m
                for m in analysed
                if (
                    m.reached_goal
                    if window.ratio_trainers == "goal-reaching"
                    else m.success == "full"
                )
            ],
        ),
    ):
        for with_one in (True, False):
            chosen = [m for m in subset if with_one or m.gamma != 1.0]
            tests.append(
                spearman(
                    f"Spearman discount factor vs ratio ({label}, "
                    f"{'with' if with_one else 'without'} γ = 1)",
                    sorted({str(m.condition) for m in chosen}),
                    [float(m.gamma or 0.0) for m in chosen],
                    [m.ratio for m in chosen],
                    family="Spearman discount factor vs ratio",
                )
            )
    return tests


def named_tests(
    conditions: list[dict[str, Any]], metrics: list[ParticipantMetrics], window: AnalysisWindow
) -> list[TestResult]:
    """Every named test of the papers on the analysed (not excluded) participants, with
    Holm-adjusted p-values per family (``FAMILIES``)."""
    names = [c["name"] for c in conditions]
    analysed = [m for m in metrics if m.excluded is None]
    groups = {n: [m for m in analysed if m.condition == n] for n in names}
    tests = pairwise_tests(names, groups, window)
    for n in names:
        tests.append(
            spearman(
                f"Spearman Success ({n})",
                [n],
                [m.ratio for m in groups[n]],
                [float(m.success_rank) for m in groups[n]],
                family="Spearman Success",
            )
        )
    tests += gamma_tests(conditions, analysed, window)
    holm(tests)
    return tests


def additional_tests(
    conditions: list[dict[str, Any]], metrics: list[ParticipantMetrics]
) -> list[TestResult]:
    names = [c["name"] for c in conditions]
    groups = _by_condition([m for m in metrics if m.excluded is None])
    tests = [
        logrank((a, b), groups.get(a, []), groups.get(b, []))
        for a, b in itertools.combinations(names, 2)
    ]
    holm(tests)
    return tests


def curves(
    conditions: list[dict[str, Any]], metrics: list[ParticipantMetrics]
) -> tuple[list[SurvivalCurve], list[GoalsCurve]]:
    groups = _by_condition([m for m in metrics if m.excluded is None])
    length = max((m.steps for m in metrics if m.excluded is None), default=0)
    survival, learning = [], []
    for c in conditions:
        group = groups.get(c["name"], [])
        curve = kaplan_meier(c["name"], group)
        if curve is not None:
            survival.append(curve)
        if group:
            learning.append(goals_curve(c["name"], group, length))
    return survival, learning


def post_training_note(snapshots: int, full: int, qualified: int) -> str | None:
    """Why a condition's post-training figures are missing, if they are."""
    if snapshots == 0:
        return "no run stored its final Ĥ (runs.final_snapshot), so nothing could be tested"
    if full == 0:
        return "no agent succeeded fully (000 runs the off-path and blocked-path tests on those)"
    if qualified == 0:
        return "every state of this map is on a shortest path: there is no off-path state"
    return None


def snapshot_of(run: dict[str, Any]) -> dict[str, Any] | str | None:
    """A run's final snapshot: parsed, or its JSON text (``Tables``), or None."""
    if "final_snapshot" in run:
        found: dict[str, Any] | None = run["final_snapshot"]
        return found
    text: str | None = run.get("final_snapshot_text")
    return None if text in (None, "null") else text


def post_train(job: tuple[dict[str, Any] | str | None, bool]) -> dict[str, Any]:
    """One final snapshot's post-training results: its positive circuit, and for a fully
    successful agent the off-path and blocked-path tests (their states and blocked cell
    found from the map's shortest paths: 000's on Loop-Maze; ``agent.posttraining``)."""
    data, full = job
    snapshot: dict[str, Any] = orjson.loads(data) if isinstance(data, str) else data or {}
    agent = TrainedAgent.from_snapshot(snapshot)
    task = task_of(TaskSpec.from_dict(snapshot["task"]))
    extra: dict[str, Any] = {
        "positive_circuit": has_positive_circuit(task, agent.reward_table(task))
    }
    if full and off_path_cells(agent.task_spec):
        off = off_path_test(agent)
        extra["off_path"] = {f"{x},{y}": steps for (x, y), steps in off.items()}
        extra["off_path_successes"] = sum(v is not None for v in off.values())
        if blocked_path_setting(agent.task_spec) is not None:
            extra["blocked_path"] = blocked_path_test(agent)
    return extra


def post_training(
    tables: Tables,
    conditions: list[dict[str, Any]],
    metrics: list[ParticipantMetrics],
    progress: Progress[Any],
    workers: int | None = None,
) -> dict[str, dict[str, Any]]:
    """000's post-training tests per condition, in the experiment's condition order, the
    agents tested on ``workers`` processes (default: every core)."""
    runs = {r["id"]: r for r in tables["runs"]}
    results: dict[str, dict[str, Any]] = {}
    analysed = [m for m in metrics if m.excluded is None and m.run_id is not None]
    snapshots = {m.run_id: snapshot_of(runs[m.run_id]) for m in analysed}
    tested = [m for m in analysed if snapshots[m.run_id]]
    jobs = [(snapshots[m.run_id], m.success == "full") for m in tested]
    outcomes = Counted(parallel_imap(post_train, jobs, workers), len(jobs))
    for m, extra in zip(tested, progress(outcomes, "post-training tests"), strict=True):
        m.extra.update(extra)
    groups = _by_condition(analysed)
    for name in (c["name"] for c in conditions):
        group = groups.get(name, [])
        if not group:
            continue
        qualified = [m for m in group if "off_path" in m.extra]
        circuits = [m.extra["positive_circuit"] for m in group if "positive_circuit" in m.extra]
        fractions = [m.extra["off_path_successes"] / len(m.extra["off_path"]) for m in qualified]
        blocked = [
            m.extra["blocked_path"] is not None for m in qualified if "blocked_path" in m.extra
        ]
        results[name] = {
            "qualified": len(qualified),
            "off_path_success_mean": float(np.mean(fractions)) if fractions else None,
            "off_path_success_se": float(np.std(fractions, ddof=1) / math.sqrt(len(fractions)))
            if len(fractions) > 1
            else None,
            "blocked_path_successes": sum(blocked),
            "blocked_path_tested": len(blocked),
            "positive_circuit_fraction": float(np.mean(circuits)) if circuits else None,
            "positive_circuits": sum(circuits),
            "snapshots": len(circuits),
            "note": post_training_note(
                len(circuits),
                sum(m.success == "full" and "positive_circuit" in m.extra for m in group),
                len(qualified),
            ),
        }
    return results


def _by_condition(metrics: list[ParticipantMetrics]) -> dict[str, list[ParticipantMetrics]]:
    groups: dict[str, list[ParticipantMetrics]] = {}
    for m in metrics:
        groups.setdefault(str(m.condition), []).append(m)
    return groups


def choose_heat_map_runs(
    conditions: list[dict[str, Any]], metrics: list[ParticipantMetrics]
) -> list[ParticipantMetrics]:
    """Up to 4 VI-TAMER continuing agents that reached the goal, spread over time to goal."""
    vi = [c["name"] for c in conditions if c["algorithm"] == "vi" and not c["episodic"]]
    if not vi:
        return []
    preferred = sorted(
        vi, key=lambda n: abs(next(c["gamma"] for c in conditions if c["name"] == n) - 0.99)
    )[0]
    pool = sorted(
        (m for m in metrics if m.excluded is None and m.condition == preferred and m.reached_goal),
        key=lambda m: (m.time_to_first_goal or 0, m.participant_id),
    )
    if len(pool) <= HEAT_MAPS:
        return pool
    picks = np.linspace(0, len(pool) - 1, HEAT_MAPS).round().astype(int)
    return [pool[i] for i in picks]


def analyze(
    tables: Tables,
    include_simulated: bool = False,
    progress: Progress[Any] = no_progress,
    heat_maps: bool = True,
    workers: int | None = None,
) -> Analysis:
    experiment = tables.experiment
    conditions = tables["conditions"]
    window = window_for(experiment.get("preset"), conditions)
    metrics = participant_metrics(tables, window, include_simulated)
    tests = named_tests(conditions, metrics, window)
    post = post_training(tables, conditions, metrics, progress, workers)
    maps: list[HeatMap] = []
    note = None
    if heat_maps:
        runs = {r["id"]: r for r in tables["runs"]}
        for m in progress(choose_heat_map_runs(conditions, metrics), "heat maps"):
            assert m.run_id is not None
            steps, presses = tables.run_rows(m.run_id)
            made = heat_map(runs[m.run_id], steps, presses, m.time_to_first_goal)
            if made is not None:
                maps.append(made)
        note = heat_map_shortfall(conditions, metrics, len(maps))
    survival, learning = curves(conditions, metrics)
    behaviour = behaviour_curves(tables, conditions, metrics, progress)
    return Analysis(
        experiment,
        window,
        include_simulated,
        conditions,
        metrics,
        summarise(conditions, metrics),
        tests,
        post,
        maps,
        note,
        additional_tests(conditions, metrics),
        survival,
        learning,
        behaviour,
    )


def behaviour_curves(
    tables: Tables,
    conditions: list[dict[str, Any]],
    metrics: list[ParticipantMetrics],
    progress: Progress[Any],
) -> list[AgreementCurve]:
    """Agreement with the target behaviour over training, per condition, when the
    experiment teaches one (replaying each analysed run)."""
    if not any(TaskSpec.from_dict(c["run_spec"]["task"]).behaviour for c in conditions):
        return []
    runs = {r["id"]: r for r in tables["runs"]}
    analysed = [m for m in metrics if m.excluded is None and m.run_id is not None]
    found: dict[str, list[RunAgreement]] = {}
    for m in progress(analysed, "target behaviour"):
        assert m.run_id is not None
        measured = agreement_by_step(runs[m.run_id], *tables.run_rows(m.run_id))
        if measured is not None:
            m.extra["final_agreement"] = measured.final
            found.setdefault(str(m.condition), []).append(measured)
    return [agreement_curve(c["name"], found[c["name"]]) for c in conditions if c["name"] in found]


def heat_map_shortfall(
    conditions: list[dict[str, Any]], metrics: list[ParticipantMetrics], drawn: int
) -> str | None:
    if drawn >= HEAT_MAPS:
        return None
    if not any(c["algorithm"] == "vi" and not c["episodic"] for c in conditions):
        return "no heat maps: they replay VI-TAMER continuing runs, and this experiment has none"
    candidates = len(choose_heat_map_runs(conditions, metrics))
    if drawn == candidates:
        return (
            f"{drawn} of {HEAT_MAPS} heat maps: they replay analysed VI-TAMER continuing runs "
            f"(of the condition with γ nearest 0.99) that reached the water, and {candidates} did"
        )
    return (
        f"{drawn} of {HEAT_MAPS} heat maps: {candidates - drawn} of the {candidates} qualifying "
        "runs never reached a step at which Ĥ's greedy path was optimal (where a map stops)"
    )
