"""The custom experiment form's condition rows, built from the fields of ``LearnerConfig``,
``StopRule`` and ``TaskSpec``: every learner setting is a column showing its default, parsed
by its type, so a new setting of the learner appears in the form without writing markup."""

from __future__ import annotations

import dataclasses
import types
import typing
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Literal

from agent.config import LearnerConfig
from agent.engine import RunSpec, StopRule
from agent.gridworld import TaskSpec
from agent.planners.registry import PLANNERS
from agent.presets import ConditionSpec

NOT_IN_FORM = ("delay", "avi_updates_per_step")
"""Learner settings the form leaves at their defaults: the delay model is a nested setting of
its own, and a budget in TD updates is set only by runs stored before trajectories."""

LABELS = {
    "algorithm": "algorithm",
    "gamma": "γ",
    "reward_model": "Ĥ model",
    "learning_rate": "α",
    "rbf_width": "RBF width",
    "bias_feature": "bias feature",
    "rbf_exp": "RBF exp",
    "vi_sweep_interval_s": "VI sweep every (s)",
    "vi_sweeps_per_step": "VI sweeps",
    "vi_sweep_order": "VI sweep order",
    "avi_trajectories_per_step": "aVI trajectories",
    "avi_depth": "aVI depth",
    "ucb_constant": "UCB c",
    "rvi_step_size": "RVI τ",
    "tie_tolerance": "tie tolerance",
    "episode_end_credit": "episode-end credit",
    "avi_plan_from": "aVI plans from",
    "ucb_at_gamma_1": "UCB at γ = 1",
}
TITLES = {
    "avi_trajectories_per_step": "planning trajectories per step, each of depth up to aVI "
    "depth (the study's medians: 589 aVI-cont, 1,004 aVI-epis)",
    "ucb_constant": "code: 2·10/(1−γ), as the authors' code; paper: 1; or a number",
    "rbf_width": "code: adjacent activation e^-2; paper: σ² = 0.05; or a number",
    "rbf_exp": "fast: the released code's approximate exponential; exact: the papers' Gaussians",
    "vi_sweep_interval_s": "one sweep every this many seconds of the schedule, as the code's "
    "timer (0.02: 40 a step, 130 over an episode's end); empty: VI sweeps at every step",
    "vi_sweep_order": "columns: the code's order (x outer); rows: row by row",
    "tie_tolerance": "0: exact ties, as the code; or a relative tolerance",
    "episode_end_credit": "as-run: presses the released code lost at an episode's end are "
    "lost; full: every press credited by the delay rule",
    "avi_plan_from": "acted-in: from the state just acted in, as the code; next: from the next",
    "ucb_at_gamma_1": "uniform: a uniform pick at every visit, as the code's infinite bonuses; "
    "least-tried: the limit c → ∞",
    "reward_model": "linear: RBF features (the grid-world studies); knn: k-nearest neighbours "
    "per action, k = ⌊√n⌋ (003, the Nexi robot)",
}
DEFAULT_TARGET = 25


@dataclass(frozen=True)
class Column:
    name: str
    """The form field of row ``i`` is ``{name}_{i}``."""
    label: str
    widget: Literal["text", "checkbox", "select"]
    default: str
    parse: Callable[[str], Any]
    choices: tuple[tuple[str, str], ...] = ()
    title: str = ""
    size: int = 4


def parser_for(hint: Any) -> tuple[Callable[[str], Any], tuple[str, ...]]:
    """How to read a form value as a field of type ``hint``, and its fixed choices (a
    ``Literal`` alone is a choice; with ``float`` beside it, a choice or a number)."""
    union = typing.get_origin(hint) in (typing.Union, types.UnionType)
    parts = typing.get_args(hint) if union else (hint,)
    literals = tuple(str(v) for p in parts if typing.get_origin(p) is Literal for v in p.__args__)
    others = [p for p in parts if typing.get_origin(p) is not Literal]
    optional = type(None) in others
    number = next((p for p in others if p in (int, float)), None)

    def parse(text: str) -> Any:
        text = text.strip()
        if text in literals:
            return text
        if optional and text == "":
            return None
        if number is None:
            raise ValueError(f"{text!r} is not one of {', '.join(literals)}")
        return number(text)

    return parse, literals if number is None else ()


def shown(value: Any) -> str:
    return "" if value is None else str(value)


def learner_columns() -> tuple[Column, ...]:
    hints = typing.get_type_hints(LearnerConfig)
    default = LearnerConfig()
    columns = []
    for field in dataclasses.fields(LearnerConfig):
        if field.name in NOT_IN_FORM:
            continue
        parse, literals = parser_for(hints[field.name])
        choices: tuple[tuple[str, str], ...] = tuple((v, v) for v in literals)
        if field.name == "algorithm":
            choices = tuple((name, entry.title) for name, entry in PLANNERS.items())
        columns.append(
            Column(
                field.name,
                LABELS.get(field.name, field.name.replace("_", " ")),
                "select" if choices else "text",
                shown(getattr(default, field.name)),
                parse,
                choices,
                TITLES.get(field.name, ""),
            )
        )
    return tuple(columns)


def run_columns() -> tuple[Column, ...]:
    task, stop = TaskSpec(), StopRule()
    return (
        Column("episodic", "episodic", "checkbox", "on" if task.episodic else "", bool),
        Column("pit", "pit", "checkbox", "on" if task.pit else "", bool),
        Column("max_steps", "max steps", "text", shown(stop.max_steps), int),
        Column("max_goals", "max goals", "text", shown(stop.max_goals), parser_for(int | None)[0]),
    )


LEARNER_COLUMNS = learner_columns()
RUN_COLUMNS = run_columns()
TARGET = Column("target", "target", "text", str(DEFAULT_TARGET), int, size=3)
COLUMNS = (*RUN_COLUMNS, *LEARNER_COLUMNS, TARGET)
"""Every column after the condition's name, in the form's order."""


def read_condition(form: Mapping[str, Any], row: int) -> tuple[ConditionSpec, int] | None:
    """Row ``row`` of the form as a condition and its target, or ``None`` if it has no name.
    Raises ``ValueError`` naming the column of a value that does not parse."""
    name = str(form.get(f"name_{row}", "")).strip()
    if not name:
        return None
    values: dict[str, Any] = {}
    for column in COLUMNS:
        text = form.get(f"{column.name}_{row}")
        if column.widget == "checkbox":
            values[column.name] = text == "on"
            continue
        try:
            values[column.name] = column.parse(column.default if text is None else str(text))
        except ValueError as error:
            raise ValueError(f"{column.label}: {error}") from error
    learner = LearnerConfig(**{c.name: values[c.name] for c in LEARNER_COLUMNS})
    pit = values["pit"]
    spec = RunSpec(
        TaskSpec(map_name="loop_maze", episodic=values["episodic"], pit=pit),
        learner,
        StopRule(values["max_steps"], values["max_goals"]),
    )
    return ConditionSpec(name, spec, "pit" if pit else "standard"), values["target"]
