"""Creating experiments and their conditions from the papers' presets."""

from __future__ import annotations

import secrets
from typing import Any

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from agent.behaviours import TargetBehaviour
from agent.engine import RunSpec
from agent.presets import PRACTICE_RUN, ConditionSpec, get_preset
from kermitbot.study.models import Condition, Experiment
from kermitbot.study.survey import SURVEY

DEMO_SLUG = "demo"


def condition_row(spec: ConditionSpec, target: int) -> Condition:
    run = spec.run
    return Condition(
        name=spec.name,
        algorithm=run.learner.algorithm,
        gamma=run.learner.gamma,
        episodic=run.task.episodic,
        map_name=run.task.map_name,
        pit=run.task.pit,
        max_steps=run.stop.max_steps,
        max_goals=run.stop.max_goals,
        instruction_variant=spec.instruction_variant,
        target_participants=target,
        run_spec=run.to_dict(),
    )


def create_experiment(
    session: Session,
    slug: str,
    conditions: list[ConditionSpec],
    *,
    name: str,
    preset: str | None = None,
    study: str | None = None,
    target_per_condition: int = 25,
    completion_code: str | None = None,
    completion_url: str | None = None,
) -> Experiment:
    variants = {c.instruction_variant for c in conditions}
    if len(variants) != 1:
        # Instructions come before assignment (a slot is reserved when training starts).
        raise ValueError("all conditions of an experiment must share one instruction variant")
    if not conditions:
        raise ValueError("an experiment needs at least one condition")
    if len({(c.run.task.map_name, c.run.task.map_text) for c in conditions}) != 1:
        # the driving practice, before assignment, is on the experiment's map
        raise ValueError("all conditions of an experiment must share one map")
    if len({c.run.task.behaviour for c in conditions}) != 1:
        # the instructions, before assignment, say what to teach
        raise ValueError("all conditions of an experiment must teach one behaviour")
    if session.scalar(select(Experiment.id).where(Experiment.slug == slug)) is not None:
        raise ValueError(f"experiment {slug!r} exists already; choose another slug")
    experiment = Experiment(
        slug=slug,
        name=name,
        study=study or slug,
        preset=preset,
        status="open",
        completion_code=completion_code or secrets.token_hex(4).upper(),
        completion_url=completion_url,
        settings={
            "instruction_variant": variants.pop(),
            "practice_run": PRACTICE_RUN.to_dict(),
            "survey": [q.to_dict() for q in SURVEY],
        },
        conditions=[condition_row(c, target_per_condition) for c in conditions],
    )
    session.add(experiment)
    session.flush()
    return experiment


def create_from_preset(
    session: Session,
    preset_name: str,
    slug: str,
    map_text: tuple[str, str] | None = None,
    behaviour: TargetBehaviour | None = None,
    **options: object,
) -> Experiment:
    """An experiment of a preset's conditions, on the preset's map or, with ``map_text``
    (name, text), on an experimenter's own; teaching ``behaviour`` if given."""
    preset = get_preset(preset_name)
    conditions = list(preset.conditions)
    if map_text is not None:
        conditions = [c.on_map(*map_text) for c in conditions]
    if behaviour is not None:
        conditions = [c.teaching(behaviour) for c in conditions]
    return create_experiment(
        session,
        slug,
        conditions,
        name=str(options.pop("name", preset.title)),
        preset=preset.name,
        **options,  # type: ignore[arg-type]
    )


def ensure_demo_study(session: Session) -> Experiment | None:
    """On first start with an empty database, the ``continuing-task`` preset as ``demo``."""
    if session.scalar(select(func.count()).select_from(Experiment)):
        return session.scalar(select(Experiment).where(Experiment.slug == DEMO_SLUG))
    return create_from_preset(session, "continuing-task", DEMO_SLUG, name="Demo: continuing task")


def practice_length(settings: dict[str, Any]) -> int:
    """Steps of the practice run an experiment stored (``Experiment.settings``)."""
    return RunSpec.from_dict(settings["practice_run"]).stop.max_steps
