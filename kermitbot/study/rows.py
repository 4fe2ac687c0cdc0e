"""The rows a practice or training run writes, as plain dicts: the live driver inserts them in
its group commits, the simulated study writes the same rows, so a simulated participant's log
is a live one's."""

from __future__ import annotations

from typing import Any

from agent.credit import FinishedStep
from agent.engine import StepTaken


def credit_rows(run_id: int, finished: tuple[FinishedStep, ...]) -> list[dict[str, Any]]:
    return [
        {"run_id": run_id, "press_seq": seq, "step_index": f.step, "share": share}
        for f in finished
        for seq, share in f.credits
    ]


def step_row(run_id: int, step: StepTaken, ordinal: int, server_time: float) -> dict[str, Any]:
    return {
        "run_id": run_id,
        "index": step.step,
        "episode": step.episode,
        "x": step.cell[0],
        "y": step.cell[1],
        "action": step.action,
        "next_x": step.next_cell[0],
        "next_y": step.next_cell[1],
        "goal": step.goal,
        "pit": step.pit,
        "td_updates": step.td_updates,
        "ordinal": ordinal,
        "server_time": server_time,
        "participant_now": step.participant_now,
    }


def press_row(
    run_id: int,
    *,
    seq: int,
    value: float,
    key: str,
    code: str | None,
    participant_time: float,
    step_on_screen: int,
    auto_repeat: bool,
    ordinal: int | None,
    server_time: float,
) -> dict[str, Any]:
    return {
        "run_id": run_id,
        "seq": seq,
        "value": value,
        "key": key,
        "code": code,
        "participant_time": participant_time,
        "server_time": server_time,
        "step_on_screen": step_on_screen,
        "auto_repeat": auto_repeat,
        "ordinal": ordinal,
    }
