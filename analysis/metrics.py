"""Exclusions and per-participant metrics, within each preset's analysis window.

Conventions (also in the report):

* **Window**, declared with each preset (``agent.presets``). ``continuing-task``: the first
  5 episodes before step 301 (steps 0–299, cut after the 5th goal), as 000 did for
  comparison with 001. Every other preset: the whole training run. Press counts and
  rates use the presses made while a step in the window was on screen.
* **Episodes finished**: goals reached in the window.
* **Time to first goal**: steps up to and including the first goal. A run that never reaches
  the water gets the window's length (it is censored there), so it ranks last in a
  Mann–Whitney test; ``reached_goal`` says which values are censored.
* **Success**: ``full`` if episodes finished ≥ the preset's threshold (its
  ``AnalysisWindow``, ``agent.presets``: 5 for ``episodic-discount`` and
  ``continuing-task``, 10 otherwise), ``partial`` if ≥ 1, ``none`` if 0.
* **Ratio** of cumulative positive to cumulative negative feedback (counts of '/' and 'z'
  presses, auto-repeats excluded): ``inf`` when there was no negative feedback (it ranks
  above every finite ratio), undefined (NaN) when there was no feedback at all.
* **Relapse** (000): an agent that finished an episode in the minimal number of steps (19
  on Loop-Maze) *during its first five episodes* relapses if a later episode is not minimal
  (longer, ending in the pit, or unfinished and already longer). Agents without such an
  episode are not counted in the relapse test.
* **Better**, in each test's result: for Fisher's test the condition with the higher share
  (the lower, for relapse); for Mann–Whitney the condition with the better *mean rank*
  (higher for episodes finished, lower for time to goal), as 000's Figure 13 defines it,
  whatever the medians say; for Spearman the sign of ρ.
* **Exclusions**, in this order: simulated (unless included), a worker's second or later
  participation, incomplete (no training run, or it did not end by its stop rule),
  non-compliant (fewer than 2 presses per 100 steps over the training run), and, where the
  experiment switches it on (``exclude_unfocused_s``), a page without keyboard focus for
  longer than that many seconds of training.
* **The page's reports** (``analysis.page_reports``), per participant: how often the
  training page lost keyboard focus and for how long in all (the run was paused meanwhile),
  the keys pressed that were neither trainer key, and the browser and display it measured
  (its frame period: the median interval between animation frames while the run was on
  screen; the practice run's if training reported none).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from agent.engine import RunSpec
from agent.gridworld import TaskSpec, make_task, shortest_path_lengths
from agent.presets import PRESETS, AnalysisWindow
from analysis.data import Row, Tables
from analysis.logs import RunLog
from analysis.page_reports import PageReport, page_report, unfocused_limit
from kermitbot.simulation.batch import SessionOutcome

SUCCESS_LEVELS = ("none", "partial", "full")


def window_for(preset: str | None, conditions: list[Row]) -> AnalysisWindow:
    """A preset's own window; an experiment of its own conditions reads whole runs and
    succeeds at its smallest goal limit (10 if none has one)."""
    if preset in PRESETS:
        return PRESETS[preset].analysis
    goals = [c["max_goals"] for c in conditions if c["max_goals"]]
    return AnalysisWindow(min(goals) if goals else 10)


@dataclass
class ParticipantMetrics:
    participant_id: int
    condition: str | None
    algorithm: str | None
    gamma: float | None
    episodic: bool | None
    simulated: bool
    excluded: str | None = None
    run_id: int | None = None
    steps: int = 0
    window_steps: int = 0
    episodes_finished: int = 0
    time_to_first_goal: int | None = None
    reached_goal: bool = False
    success: str = "none"
    positive: int = 0
    negative: int = 0
    ratio: float = math.nan
    feedback_per_100_steps: float = 0.0
    had_optimal_episode: bool = False
    """A minimal-time episode among the first five: the relapse test's population (000)."""
    relapses: int = 0
    pits: int = 0
    td_updates_per_step: float = 0.0
    planning_trajectories_per_step: int | None = None
    """aVI-TAMER: the run's planning budget, trajectories per step (the unit of the study's
    medians, 589 aVI-cont and 1,004 aVI-epis); ``None`` for other planners, and for runs
    stored with a budget in TD updates (``td_updates_per_step`` is their measure)."""
    goal_steps: list[int] = field(default_factory=list)
    """Indices of the steps that reached the water, over the whole run (the learning curves
    and the further windows read it)."""
    focus_losses: int = 0
    unfocused_s: float = 0.0
    other_keys: int = 0
    browser: str | None = None
    frame_period_ms: float | None = None
    device_pixel_ratio: float | None = None
    window_width: int | None = None
    window_height: int | None = None
    user_agent: str | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def relapsed(self) -> bool:
        return self.relapses > 0

    @property
    def success_rank(self) -> int:
        return SUCCESS_LEVELS.index(self.success)


def group_by(rows: list[Row], key: str) -> dict[Any, list[Row]]:
    groups: dict[Any, list[Row]] = {}
    for row in rows:
        groups.setdefault(row[key], []).append(row)
    return groups


def episode_lengths(log: RunLog, window_end: int) -> list[tuple[int, str]]:
    """(length, how it ended: goal, pit or open) for each episode within the window."""
    ends = sorted(
        [(int(i), "goal") for i in log.goal_steps if i < window_end]
        + [(int(i), "pit") for i in log.pit_steps if i < window_end]
    )
    episodes: list[tuple[int, str]] = []
    previous = -1
    for end, how in ends:
        episodes.append((end - previous, how))
        previous = end
    last = min(window_end, log.steps)
    if previous + 1 < last:
        episodes.append((last - previous - 1, "open"))
    return episodes


RELAPSE_EPISODES = 5
"""000: the minimal episode that a relapse follows must be one of the first five."""


def count_relapses(episodes: list[tuple[int, str]], minimal: int) -> tuple[bool, int]:
    """(had a minimal episode among the first five, how many later episodes were not)."""
    first = next(
        (
            i
            for i, (n, end) in enumerate(episodes[:RELAPSE_EPISODES])
            if end == "goal" and n == minimal
        ),
        None,
    )
    if first is None:
        return False, 0
    later = episodes[first + 1 :]
    relapses = sum(1 for n, end in later if end == "pit" or n > minimal)
    return True, relapses


@functools.lru_cache(maxsize=64)
def minimal_episode(task: TaskSpec) -> int:
    """Moves from the start to the water on the shortest path."""
    made = make_task(task)
    return int(shortest_path_lengths(made, made.goal)[made.start])


def participant_metrics(
    tables: Tables, window: AnalysisWindow, include_simulated: bool
) -> list[ParticipantMetrics]:
    conditions = {c["id"]: c for c in tables["conditions"]}
    training = {r["participant_id"]: r for r in tables["runs"] if r["phase"] == "training"}
    practice = {r["participant_id"]: r["id"] for r in tables["runs"] if r["phase"] == "practice"}
    # rows put together by hand (no events, no experiment row) have reported nothing
    events = group_by(tables.rows.get("session_events", []), "participant_id")
    experiment = (tables.rows.get("experiments") or [{}])[0]
    limit = unfocused_limit(experiment.get("settings"))
    logs = tables.run_logs()
    results = []
    for p in tables["participants"]:
        condition = conditions.get(p["condition_id"])
        m = ParticipantMetrics(
            participant_id=p["id"],
            condition=condition["name"] if condition else None,
            algorithm=condition["algorithm"] if condition else None,
            gamma=condition["gamma"] if condition else None,
            episodic=condition["episodic"] if condition else None,
            simulated=bool(p["simulated"]),
        )
        results.append(m)
        run = training.get(p["id"])
        if run is not None:
            m.run_id = run["id"]
            measure(m, run, logs.run(run["id"]), window)
            take_page_report(m, page_report(events.get(p["id"], []), run, practice.get(p["id"])))
        m.excluded = exclusion(p, run, m, include_simulated, limit)
    return results


def take_page_report(m: ParticipantMetrics, report: PageReport) -> None:
    m.focus_losses = report.focus_losses
    m.unfocused_s = round(report.unfocused_s, 3)
    m.other_keys = report.other_keys
    m.browser = report.browser
    m.frame_period_ms = report.frame_period_ms
    if report.display:
        m.device_pixel_ratio = report.display.get("device_pixel_ratio")
        m.window_width = report.display.get("window_width")
        m.window_height = report.display.get("window_height")
        m.user_agent = report.display.get("user_agent")


def measure(m: ParticipantMetrics, run: Row, log: RunLog, window: AnalysisWindow) -> None:
    spec = RunSpec.from_dict(run["run_spec"])
    m.goal_steps = log.goal_steps.tolist()
    end = window.end_at(m.goal_steps, log.steps)
    goals_at = [i for i in m.goal_steps if i < end]
    m.steps = log.steps
    m.window_steps = end
    m.episodes_finished = len(goals_at)
    m.reached_goal = bool(goals_at)
    m.time_to_first_goal = goals_at[0] + 1 if goals_at else end
    if m.episodes_finished >= window.threshold:
        m.success = "full"
    elif m.episodes_finished >= 1:
        m.success = "partial"
    m.positive = int(np.searchsorted(log.positive_steps, end))
    m.negative = int(np.searchsorted(log.negative_steps, end))
    if m.negative:
        m.ratio = m.positive / m.negative
    elif m.positive:
        m.ratio = math.inf
    m.feedback_per_100_steps = 100.0 * log.presses / log.steps if log.steps else 0.0
    m.had_optimal_episode, m.relapses = count_relapses(
        episode_lengths(log, end), minimal_episode(spec.task)
    )
    m.pits = int(np.count_nonzero(log.pit_steps < end))
    m.td_updates_per_step = log.td_updates_median
    if spec.learner.algorithm == "avi":
        m.planning_trajectories_per_step = spec.learner.avi_trajectories_per_step


def exclusion(
    p: Row,
    run: Row | None,
    m: ParticipantMetrics,
    include_simulated: bool,
    unfocused_limit_s: float | None = None,
) -> str | None:
    if p["simulated"] and not include_simulated:
        return "simulated"
    if p.get("earlier_participations", 0):
        return "repeat participation"
    if run is None or run["end_reason"] not in ("goals", "steps"):
        return "incomplete"
    if m.feedback_per_100_steps < 2.0:
        return "non-compliant (< 2 presses per 100 steps)"
    if unfocused_limit_s is not None and m.unfocused_s > unfocused_limit_s:
        return f"without keyboard focus (> {unfocused_limit_s:g} s)"
    return None


def outcome_metrics(
    outcome: SessionOutcome, window: AnalysisWindow, index: int = 0
) -> ParticipantMetrics:
    """A simulated session's measures and exclusion, as a stored participant's are measured."""
    spec = RunSpec.from_dict(outcome.run_spec)
    m = ParticipantMetrics(
        participant_id=index,
        condition=outcome.condition,
        algorithm=spec.learner.algorithm,
        gamma=spec.learner.gamma,
        episodic=spec.task.episodic,
        simulated=True,
        run_id=index,
    )
    run = {"run_spec": outcome.run_spec, "end_reason": outcome.end_reason}
    log = RunLog.of(outcome.goals, outcome.pits, outcome.td_updates, outcome.presses)
    measure(m, run, log, window)
    m.excluded = exclusion({"simulated": True}, run, m, include_simulated=True)
    m.extra["positive_circuit"] = outcome.positive_circuit
    return m
