"""Small factories for app tests: short experiments, participants at a given stage."""

from __future__ import annotations

from fastapi.testclient import TestClient
from sqlalchemy import select
from sqlalchemy.orm import Session

from agent.config import LearnerConfig
from agent.engine import RunSpec, StopRule
from agent.gridworld import TaskSpec
from agent.presets import ConditionSpec
from app.services import Services
from kermitbot.study.experiments import create_experiment
from kermitbot.study.models import Experiment, Participant


def short_conditions(max_steps: int = 12, pit: bool = False) -> list[ConditionSpec]:
    variant = "pit" if pit else "standard"
    return [
        ConditionSpec(
            "vi-0.99",
            RunSpec(TaskSpec(pit=pit), LearnerConfig(gamma=0.99), StopRule(max_steps, 10)),
            variant,
        ),
        ConditionSpec(
            "avi-0.99",
            RunSpec(
                TaskSpec(pit=pit),
                LearnerConfig(algorithm="avi", gamma=0.99, avi_trajectories_per_step=5),
                StopRule(max_steps, 10),
            ),
            variant,
        ),
    ]


def services(client: TestClient) -> Services:
    value: Services = client.app.state.services  # type: ignore[attr-defined]
    return value


def create_short_experiment(
    client: TestClient, slug: str = "short", study: str | None = None, max_steps: int = 12
) -> Experiment:
    with services(client).db.transaction() as session:
        return create_experiment(
            session,
            slug,
            short_conditions(max_steps),
            name="Short test experiment",
            study=study,
            completion_code="C0DE42",
        )


def start_in_one_condition(client: TestClient, slug: str, condition: ConditionSpec) -> str:
    """An experiment of one condition, and a participant of it at the control period."""
    with services(client).db.transaction() as session:
        create_experiment(session, slug, [condition], name=slug, completion_code="C0DE42")
    token = enter(client, slug, PROLIFIC_PID="p1", STUDY_ID="s", SESSION_ID="x")
    to_control(client, token)
    return token


def enter(client: TestClient, slug: str, **params: str) -> str:
    """Follow a recruitment link; return the participant token."""
    response = client.get(f"/study/{slug}", params=params, follow_redirects=False)
    assert response.status_code == 303, response.text
    location: str = response.headers["location"]
    return location.rsplit("/", 1)[-1]


def participant(session: Session, token: str) -> Participant:
    found = session.scalar(select(Participant).where(Participant.token == token))
    assert found is not None
    return found


def to_control(client: TestClient, token: str) -> None:
    assert client.post(f"/p/{token}/consent", data={"agree": "yes"}).status_code == 200
    assert client.post(f"/p/{token}/instructions").status_code == 200


ADMIN_PASSWORD = "correct horse battery"


def log_in(client: TestClient, password: str = ADMIN_PASSWORD) -> str:
    """Log in as the first admin; returns the session's CSRF token."""
    response = client.post("/admin/login", data={"username": "admin", "password": password})
    assert response.status_code == 200, response.text
    marker = 'data-csrf="'
    start = response.text.index(marker) + len(marker)
    return response.text[start : response.text.index('"', start)]
