"""The progress bar's parts and minutes, against hand-computed figures."""

from __future__ import annotations

from fastapi.testclient import TestClient

from app.progress import progress
from app.routes.pages import journey

from .factories import create_short_experiment, enter, services


def test_minutes_left_from_each_part() -> None:
    # the study's clock: 60 practice steps and 450 training steps of 0.8 s. Minutes per part:
    # consent 1, instructions 2, driving 1.5, practice 0.8 + 0.5, training 6 + 0.5, survey 2
    journey = progress("practice", 0.8, 60, 450)
    assert [p.stage for p in journey.parts] == [
        "consent",
        "instructions",
        "control",
        "practice",
        "training",
        "survey",
    ]
    # suffix sums 14.3, 13.3, 11.3, 9.8, 8.5, 2, rounded up
    assert [p.minutes_left for p in journey.parts] == [15, 14, 12, 10, 9, 2]
    assert journey.current == 3 and journey.here.name == "Practice training"


def test_the_consent_page_promises_the_duration_the_bar_counts_down(client: TestClient) -> None:
    experiment = create_short_experiment(client, max_steps=450)
    settings = services(client).settings
    longest = experiment.conditions[0].max_steps
    step_s = settings.step_ms / 1000
    assert settings.practice_steps is not None
    expected = progress("consent", step_s, settings.practice_steps, longest).parts[0]
    token = enter(client, "short")
    page = client.get(f"/p/{token}").text
    assert f"It takes about {expected.minutes_left} minutes." in page
    assert f"Part 1 of 6 · about {expected.minutes_left} min left" in page


def test_without_an_override_the_practice_is_as_long_as_the_experiment_stored_it(
    client: TestClient,
) -> None:
    experiment = create_short_experiment(client, max_steps=450)
    settings = services(client).settings.model_copy(update={"practice_steps": None, "step_ms": 800})
    bar = journey(experiment, "consent", settings)
    step_s = settings.step_ms / 1000
    assert bar == progress("consent", step_s, 60, 450)  # the papers' practice: 60 steps
    assert bar != progress("consent", step_s, 4, 450)
