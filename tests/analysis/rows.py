"""Step rows for the metrics tests, made from episodes."""

from __future__ import annotations

from typing import Any


def steps_for(run_id: int, episodes: list[tuple[int, str]]) -> list[dict[str, Any]]:
    """Step rows: each episode (length, 'goal' | 'pit' | 'open')."""
    rows: list[dict[str, Any]] = []
    for episode, (length, end) in enumerate(episodes):
        for k in range(length):
            last = k == length - 1
            goal, pit = last and end == "goal", last and end == "pit"
            row = {
                "run_id": run_id,
                "index": len(rows),
                "episode": episode,
                "goal": goal,
                "pit": pit,
            }
            rows.append({**row, "td_updates": 4800})
    return rows
