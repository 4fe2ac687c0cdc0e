"""A study's runs as Minari datasets (Farama's offline-RL format): one dataset per condition,
an episode per trip from the start to the water (or the pit) or to the run's end, with the
human presses, their times and the credit they gave, so that a method of learning from
human reward can be evaluated on real trainers' feedback.

Each step ``t`` of an episode is ``observations[t]`` (the robot's cell, the state index of
``kermitbot.environments``), ``actions[t]`` and ``rewards[t]`` (the environment's −1 a move;
the learner never saw it). What the trainer did is in ``infos[t + 1]``, the info returned
with that step, as arrays of fixed width (``infos[0]``, the reset's, has no step):

- ``run``, ``participant``, ``step``: the run's and participant's ids, the run's step index;
- ``shown_time``: when the participant's page drew the move (their clock, Unix seconds);
- ``human_reward``: the step's label, Σ credit share × press value (what Ĥ learned from);
- ``press_seq``, ``press_time``, ``press_value``, ``press_auto_repeat``: the presses made
  while this move was on screen (seq −1 and time NaN where a slot is empty);
- ``credit_seq``, ``credit_share``: the presses that credited this step, and how much.

A condition's dataset metadata carries the experiment, the condition's run spec (task,
learner, stop rule) and the credit rule; participants the analysis excludes are exported
too, listed in the metadata's ``excluded_participants``.
"""

from __future__ import annotations

import json
import math
import os
import warnings
from collections import Counter, defaultdict
from collections.abc import Iterator
from contextlib import contextmanager
from importlib.metadata import version
from pathlib import Path
from typing import Any

import numpy as np

from agent.engine import RunSpec
from agent.gridworld import make_task
from analysis.data import Row, Tables
from analysis.metrics import participant_metrics, window_for
from kermitbot.environments import GRID_WORLD_ID, STEP_COST

NAMESPACE = "kermitbot"


@contextmanager
def datasets_in(folder: Path) -> Iterator[None]:
    """Minari keeps datasets where ``MINARI_DATASETS_PATH`` says: here, while writing."""
    before = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = str(folder)
    try:
        yield
    finally:
        if before is None:
            del os.environ["MINARI_DATASETS_PATH"]
        else:
            os.environ["MINARI_DATASETS_PATH"] = before


def dataset_id(slug: str, condition: str, phase: str) -> str:
    safe = "".join(c if c.isalnum() or c in "._-" else "_" for c in condition)
    return f"{NAMESPACE}/{slug}/{safe}-{phase}-v0"


def _slots(values: list[Any], width: int, pad: Any, dtype: Any) -> np.ndarray:
    return np.array(values + [pad] * (width - len(values)), dtype=dtype)


def episodes_of_run(
    run: Row,
    steps: list[Row],
    presses: list[Row],
    credits: list[Row],
    widths: tuple[int, int],
    first_id: int,
) -> list[Any]:
    """The run's episode buffers: split at each move into the water or the pit."""
    from minari.data_collector import EpisodeBuffer

    task = make_task(RunSpec.from_dict(run["run_spec"]).task)
    on_screen: dict[int, list[Row]] = defaultdict(list)
    for press in sorted(presses, key=lambda p: p["seq"]):
        on_screen[press["step_on_screen"]].append(press)
    credited: dict[int, list[Row]] = defaultdict(list)
    for credit in sorted(credits, key=lambda c: c["press_seq"]):
        credited[credit["step_index"]].append(credit)
    values = {p["seq"]: p["value"] for p in presses}
    press_width, credit_width = widths

    def info(step: Row | None) -> dict[str, Any]:
        fell = on_screen.get(step["index"], []) if step else []
        gave = credited.get(step["index"], []) if step else []
        shown = step["shown_time"] if step and step["shown_time"] is not None else math.nan
        return {
            "run": np.int64(run["id"]),
            "participant": np.int64(run["participant_id"]),
            "step": np.int64(step["index"] if step else -1),
            "shown_time": np.float64(shown),
            "human_reward": np.float64(sum(c["share"] * values[c["press_seq"]] for c in gave)),
            "press_seq": _slots([p["seq"] for p in fell], press_width, -1, np.int64),
            "press_time": _slots(
                [p["participant_time"] for p in fell], press_width, math.nan, np.float64
            ),
            "press_value": _slots([p["value"] for p in fell], press_width, 0.0, np.float64),
            "press_auto_repeat": _slots(
                [bool(p["auto_repeat"]) for p in fell], press_width, False, np.bool_
            ),
            "credit_seq": _slots([c["press_seq"] for c in gave], credit_width, -1, np.int64),
            "credit_share": _slots([c["share"] for c in gave], credit_width, 0.0, np.float64),
        }

    episodes: list[Any] = []
    current: list[Row] = []
    ordered = sorted(steps, key=lambda s: s["index"])
    for position, step in enumerate(ordered):
        current.append(step)
        ends = step["goal"] or step["pit"]
        if not ends and position < len(ordered) - 1:
            continue
        observations = [task.state_of((s["x"], s["y"])) for s in current]
        observations.append(task.state_of((current[-1]["next_x"], current[-1]["next_y"])))
        step_infos = [info(None)] + [info(s) for s in current]
        episodes.append(
            EpisodeBuffer(
                id=first_id + len(episodes),
                observations=observations,
                actions=[s["action"] for s in current],
                rewards=[STEP_COST] * len(current),
                terminations=[bool(s["goal"] or s["pit"]) for s in current],
                truncations=[False] * (len(current) - 1) + [not ends],
                infos={k: info_column([i[k] for i in step_infos]) for k in step_infos[0]},
            )
        )
        current = []
    return episodes


def write_minari(
    tables: Tables,
    out: Path,
    phase: str = "training",
    include_simulated: bool = False,
    author: str | None = None,
    author_email: str | None = None,
) -> list[Path]:
    """One Minari dataset per condition under ``out``; returns their folders. ``author``
    and ``author_email``: who publishes the data (for datasets shared with others)."""
    import minari

    experiment = tables.experiment
    window = window_for(experiment.get("preset"), tables["conditions"])
    excluded = {
        m.participant_id: m.excluded
        for m in participant_metrics(tables, window, include_simulated)
        if m.excluded is not None
    }
    participants = {
        p["id"]: p for p in tables["participants"] if include_simulated or not p["simulated"]
    }
    runs = [
        r for r in tables["runs"] if r["phase"] == phase and r["participant_id"] in participants
    ]
    by_run: dict[str, dict[int, list[Row]]] = {
        name: defaultdict(list) for name in ("steps", "presses", "credits")
    }
    for name, rows in by_run.items():
        for row in tables[name]:
            rows[row["run_id"]].append(row)
    conditions = {c["id"]: c for c in tables["conditions"]}
    written: list[Path] = []
    out.mkdir(parents=True, exist_ok=True)
    with datasets_in(out):
        for condition_id, condition in sorted(conditions.items()):
            chosen = [
                r for r in runs if r["condition_id"] == condition_id and by_run["steps"][r["id"]]
            ]
            if not chosen:
                continue
            widths = (
                widest(by_run["presses"], chosen, "step_on_screen"),
                widest(by_run["credits"], chosen, "step_index"),
            )
            episodes: list[Any] = []
            for run in sorted(chosen, key=lambda r: r["id"]):
                episodes += episodes_of_run(
                    run,
                    by_run["steps"][run["id"]],
                    by_run["presses"][run["id"]],
                    by_run["credits"][run["id"]],
                    widths,
                    len(episodes),
                )
            spec = RunSpec.from_dict(chosen[0]["run_spec"]).to_dict()
            name = dataset_id(experiment["slug"], condition["name"], phase)
            with warnings.catch_warnings():
                # no public address of the code to link: its version is in the metadata;
                # a contact only for datasets to publish
                warnings.filterwarnings("ignore", "`code_permalink` is set to None")
                warnings.filterwarnings("ignore", "`author_email` is set to None")
                dataset = minari.create_dataset_from_buffers(
                    name,
                    episodes,
                    env=minari_env(spec["task"]),
                    eval_env=minari_env(spec["task"]),  # the task the trainers taught
                    data_format="arrow",
                    author=author or "Kermitbot",
                    author_email=author_email,
                    algorithm_name=f"human trainers teaching {condition['algorithm']}",
                    description=(
                        f"{experiment['name']} ({experiment['slug']}), condition "
                        f"{condition['name']}: {len(chosen)} {phase} runs by human trainers. "
                        "Per step infos: the trainer's presses, their times and the credit "
                        "they gave (kermitbot analysis/minari_export.py)."
                    ),
                )
            dataset.storage.update_metadata(
                {
                    "kermitbot_experiment": json.dumps(
                        {"slug": experiment["slug"], "name": experiment["name"]}
                    ),
                    "kermitbot_condition": condition["name"],
                    "kermitbot_phase": phase,
                    "kermitbot_version": version("kermitbot"),
                    "kermitbot_run_spec": json.dumps(spec, sort_keys=True),
                    "kermitbot_credit": (
                        "a press at participant time τ credits step k, on screen during "
                        "[t_k, t_k+1), with |[τ − high, τ − low] ∩ [t_k, t_k+1)| / (high − "
                        "low); low, high as in the run spec's learner"
                    ),
                    "kermitbot_excluded_participants": json.dumps(
                        {
                            str(r["participant_id"]): excluded[r["participant_id"]]
                            for r in chosen
                            if r["participant_id"] in excluded
                        },
                        sort_keys=True,
                    ),
                }
            )
            written.append(out / name)
    return written


def info_column(values: list[Any]) -> Any:
    """One info's values over an episode as Minari's Arrow storage keeps them: slots as a
    2-D array; a number a step as a list (Minari 0.5 reads a 1-D array back wrongly)."""
    if np.ndim(values[0]):
        return np.stack(values)
    return [v.item() for v in values]


def widest(rows: dict[int, list[Row]], runs: list[Row], step_key: str) -> int:
    """The most rows any one step of these runs has (a slot width; at least one)."""
    counts = [Counter(row[step_key] for row in rows[run["id"]]) for run in runs]
    return max([1] + [n for count in counts for n in count.values()])


def minari_env(task: dict[str, Any]) -> Any:
    import gymnasium

    return gymnasium.make(GRID_WORLD_ID, task=task).spec
