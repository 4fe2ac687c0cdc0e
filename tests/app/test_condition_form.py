"""The custom experiment's condition rows are LearnerConfig's fields, with their defaults."""

from __future__ import annotations

import dataclasses

import pytest
from fastapi.testclient import TestClient

from agent.config import LearnerConfig
from agent.engine import StopRule
from agent.gridworld import TaskSpec
from agent.stored import LEGACY_CHOICES
from app.admin.condition_form import COLUMNS, LEARNER_COLUMNS, NOT_IN_FORM, read_condition
from tests.app.factories import log_in


def defaults_form(row: int = 0) -> dict[str, str]:
    form = {f"name_{row}": "c"}
    for column in COLUMNS:
        if column.widget != "checkbox" or column.default:
            form[f"{column.name}_{row}"] = column.default
    return form


def test_every_learner_setting_is_a_column() -> None:
    settings = {f.name for f in dataclasses.fields(LearnerConfig)} - set(NOT_IN_FORM)
    assert {c.name for c in LEARNER_COLUMNS} == settings
    assert {"algorithm", "gamma", "learning_rate", "rbf_width", "ucb_constant"} <= settings


def test_a_row_left_at_its_defaults_is_the_default_condition() -> None:
    read = read_condition(defaults_form(), 0)
    assert read is not None
    condition, target = read
    assert condition.run.learner == LearnerConfig()
    assert condition.run.stop == StopRule()
    assert condition.run.task == TaskSpec()
    assert target == 25


def test_the_released_codes_choices_default_and_the_papers_are_selectable() -> None:
    shown = {c.name: c.default for c in LEARNER_COLUMNS}
    assert (shown["rbf_exp"], shown["vi_sweep_interval_s"], shown["vi_sweep_order"]) == (
        "fast",
        "0.02",
        "columns",
    )
    assert (shown["episode_end_credit"], shown["avi_plan_from"]) == ("as-run", "acted-in")
    form = {
        **defaults_form(),
        "rbf_exp_0": "exact",
        "vi_sweep_interval_s_0": "",
        "vi_sweep_order_0": "rows",
        "episode_end_credit_0": "full",
        "avi_plan_from_0": "next",
        "ucb_at_gamma_1_0": "least-tried",
        "tie_tolerance_0": "1e-9",
    }
    read = read_condition(form, 0)
    assert read is not None
    # the papers' reading, which runs stored before these choices ran with
    assert read[0].run.learner == dataclasses.replace(
        LearnerConfig(), **LEGACY_CHOICES, tie_tolerance=1e-9
    )


def test_values_are_read_by_their_types() -> None:
    form = {
        **defaults_form(),
        "algorithm_0": "avi",
        "rbf_width_0": "paper",
        "ucb_constant_0": "3.5",
        "learning_rate_0": "0.05",
        "avi_depth_0": "12",
        "max_goals_0": "",
        "episodic_0": "on",
    }
    read = read_condition(form, 0)
    assert read is not None
    learner = read[0].run.learner
    assert (learner.algorithm, learner.rbf_width, learner.ucb_constant) == ("avi", "paper", 3.5)
    assert (learner.learning_rate, learner.avi_depth) == (0.05, 12)
    assert read[0].run.stop.max_goals is None and read[0].run.task.episodic


@pytest.mark.parametrize(
    ("field", "value", "says"),
    [("gamma", "high", "γ"), ("algorithm", "ppo", "algorithm"), ("avi_depth", "1.5", "aVI depth")],
)
def test_a_bad_value_names_its_column(field: str, value: str, says: str) -> None:
    with pytest.raises(ValueError, match=says):
        read_condition({**defaults_form(), f"{field}_0": value}, 0)


def test_a_row_without_a_name_is_no_condition() -> None:
    assert read_condition({**defaults_form(), "name_0": " "}, 0) is None


def test_the_page_shows_every_column_with_its_default(client: TestClient) -> None:
    log_in(client)
    page = client.get("/admin").text
    for column in LEARNER_COLUMNS:
        assert f'name="{column.name}_0"' in page and f'name="{column.name}_5"' in page
    assert 'name="learning_rate_0" value="0.2"' in page  # LearnerConfig's α
    assert '<option value="vi" selected>VI-TAMER</option>' in page


def test_a_bad_value_is_refused_with_its_column(client: TestClient) -> None:
    csrf = log_in(client)
    form = {"csrf": csrf, "slug": "bad", **defaults_form(), "learning_rate_0": "fast"}
    response = client.post("/admin/experiments/custom", data=form)
    assert response.status_code == 400 and "α" in response.text
