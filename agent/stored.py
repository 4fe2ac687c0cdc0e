"""Every older shape of what Kermitbot stores, and what it means now: the one place that
upgrades a stored run spec, learner configuration or snapshot to the current shape, so that
a stored run replays as it ran. The readers (``RunSpec.from_dict``, ``load_run_spec``,
``LearnerConfig.from_dict``, ``planner_from_dict``, ``CreditAssigner.from_dict``) upgrade
through here and read only the current shape."""

from __future__ import annotations

from typing import Any

LEGACY_CHOICES: dict[str, Any] = {
    "rbf_exp": "exact",
    "vi_sweep_interval_s": None,
    "vi_sweep_order": "rows",
    "episode_end_credit": "full",
    "avi_plan_from": "next",
    "ucb_at_gamma_1": "least-tried",
}
"""What a learner configuration stored before each choice existed ran with: its value for a
stored configuration that does not name it (every stored configuration names
``tie_tolerance``)."""

PLANNER_SNAPSHOTS_BEFORE: dict[str, dict[str, Any]] = {
    "vi": {"sweep_interval_s": None, "order": "rows"},  # sweeps counted, row by row
    "avi": {"at_gamma_one": "least-tried", "trajectories_per_step": None, "updates_per_step": None},
}
"""What a planner snapshot stored before a field existed ran with, by planner kind."""

CONTROL_MAX_STEPS = 500
"""The control period's cap on moves, fixed before control specs recorded it."""


def learner_settings(data: dict[str, Any]) -> dict[str, Any]:
    """A stored learner configuration in the current shape (``LearnerConfig``'s fields)."""
    values = {**LEGACY_CHOICES, **data}
    if values.get("avi_updates_per_step") is not None:
        # stored before aVI-TAMER's budget was counted in trajectories: a budget of TD updates,
        # replayed as it ran (``agent.planners.uct``)
        values.setdefault("avi_trajectories_per_step", None)
    return values


def planner_snapshot(data: dict[str, Any]) -> dict[str, Any]:
    """A stored planner snapshot in its kind's current shape."""
    return {**PLANNER_SNAPSHOTS_BEFORE.get(str(data.get("kind")), {}), **data}


def control_spec(data: dict[str, Any]) -> dict[str, Any]:
    """A stored control-period spec in the current shape."""
    return {"max_steps": CONTROL_MAX_STEPS, **data}


def credit_snapshot(data: dict[str, Any]) -> dict[str, Any]:
    """A stored credit assigner: one stored before presses were lost at an episode's end
    lost none."""
    return {"episode_end_loss": None, **data}
