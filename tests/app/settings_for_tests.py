"""The app tests' settings: a fast study clock and limits that a test client does not meet."""

from __future__ import annotations

from app.settings import Settings


def make_settings(database_url: str, **overrides: object) -> Settings:
    values: dict[str, object] = {
        "database_url": database_url,
        "step_ms": 10,
        "episode_end_pause_ms": 12.5,  # the study's 1 s is 1.25 steps of 0.8 s
        "practice_steps": 4,
        "abandon_after_s": 30.0,
        "secret_key": "test-key",
        "group_commit_ms": 1.0,
        "newcomers_per_address": 1_000_000,  # every test client has the same address
        "admin_username": "admin",
        "admin_password": "correct horse battery",
    }
    values.update(overrides)
    return Settings(**values)  # type: ignore[arg-type]
