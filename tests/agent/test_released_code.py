"""A differential test against the authors' released study code: its own outputs for fixed
inputs (``tests/fixtures/released_code/``, described in the README there), fed to
Kermitbot's agent with its defaults, must come out the same to 1e-9 (most of them bit for
bit); the papers' description, selectable, must differ where the code did something else."""

from __future__ import annotations

import functools
import json
import struct
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from agent.config import LearnerConfig
from agent.credit import FinishedStep
from agent.features import FloatArray, rbf_centres, state_features
from agent.gridworld import Cell, Task, TaskSpec, make_task
from agent.learner import Learner
from agent.planners import ValueIteration
from agent.reward_model import LinearRewardModel

FIXTURE = Path(__file__).parents[1] / "fixtures" / "released_code" / "released-code-vi.json"
CODE_TO_OURS = (3, 2, 1, 0)
"""The code's actions (right, left, down, up) as ours (up, down, left, right)."""


@functools.cache
def released() -> dict[str, Any]:
    data: dict[str, Any] = json.loads(FIXTURE.read_text())
    return data


def double(bits: str) -> float:
    value: float = struct.unpack(">d", bytes.fromhex(bits))[0]
    return value


def cell(pair: list[int]) -> Cell:
    return (int(pair[0]), int(pair[1]))


def table_of(rows: list[list[str]], task: Task) -> FloatArray:
    """A table of the code's (its state order, its action order) in ours."""
    table = np.zeros((task.n_states, 4))
    for pair, row in zip(released()["states"], rows, strict=True):
        for code_action, bits in enumerate(row):
            table[task.state_of(cell(pair)), CODE_TO_OURS[code_action]] = double(bits)
    return table


def samples_of(name: str) -> list[tuple[Cell, int, float]]:
    return [
        ((x, y), CODE_TO_OURS[a], double(label)) for x, y, a, label in released()[name]["samples"]
    ]


def code_feature_order() -> list[int]:
    """Our feature columns in the order of an action block of the code's: its 36 RBF
    centres (x outer), then the bias."""
    column = {c: i for i, c in enumerate(rbf_centres(6, 6))}
    centres = [(round(double(x)), round(double(y))) for x, y in released()["rbf_means"]]
    return [column[c] for c in centres] + [len(column)]


def loop_maze(episodic: bool = False, pit: bool = False) -> Task:
    return make_task(TaskSpec(episodic=episodic, pit=pit))


# --- features ---------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("recorded", "exp"), [("features_as_run", "fast"), ("features_exact_exp", "exact")]
)
def test_every_feature_is_the_released_codes(recorded: str, exp: str) -> None:
    """Fast: Schraudolph's exponential, bit for bit; exact: the code's Math.exp path."""
    task = loop_maze()
    ours = state_features(task, exp=exp)  # type: ignore[arg-type]
    in_code_order = code_feature_order()
    for pair, blocks in zip(released()["states"], released()[recorded], strict=True):
        row = ours[task.state_of(cell(pair))]
        for code_action, block in enumerate(blocks):
            assert block["offset"] == 37 * code_action and block["rest_zero"]
            theirs = np.array([double(b) for b in block["block"]])
            mine = row[in_code_order]
            if exp == "fast":
                assert mine.tolist() == theirs.tolist()
            else:
                np.testing.assert_allclose(mine, theirs, rtol=0, atol=1e-9)


def test_the_fast_exponential_is_the_codes_and_differs_from_the_papers_gaussians() -> None:
    task = loop_maze()
    fast, exact = state_features(task), state_features(task, exp="exact")
    own = rbf_centres(6, 6).index((2, 3))
    assert fast[task.state_of((2, 3)), own] == pytest.approx(0.97101, abs=1e-5)
    assert exact[task.state_of((2, 3)), own] == 1.0
    assert fast[task.state_of((3, 3)), own] == pytest.approx(0.13208, abs=1e-5)  # adjacent
    assert 0.02 < np.abs(fast - exact).max() < 0.03


# --- Ĥ ------------------------------------------------------------------------------------
def learned_table(samples: list[tuple[Cell, int, float]], exp: str = "fast") -> FloatArray:
    task = loop_maze()
    model = LinearRewardModel(state_features(task, exp=exp))  # type: ignore[arg-type]
    for c, action, label in samples:
        model.update(task.state_of(c), action, label)
    return model.table()


def test_the_reward_model_learns_what_the_released_code_learned_from_the_same_samples() -> None:
    task = loop_maze()
    table = learned_table(samples_of("random200"))
    np.testing.assert_allclose(table, table_of(released()["random200"]["table"], task), atol=1e-9)
    model = LinearRewardModel(state_features(task))
    for c, action, label in samples_of("random200"):
        model.update(task.state_of(c), action, label)
    in_code_order = code_feature_order()
    weights = [double(w) for w in released()["random200"]["weights"]]
    for code_action in range(4):
        block = weights[37 * code_action : 37 * (code_action + 1)]
        ours = model.weights[CODE_TO_OURS[code_action]]
        mine = ours[in_code_order]
        np.testing.assert_allclose(mine, block, atol=1e-9)


@pytest.mark.parametrize("name", ["negative200", "neartie"])
def test_other_sample_sets_give_the_tables_the_code_planned_on(name: str) -> None:
    task = loop_maze()
    (recorded, *_) = [run["table"] for run in released()["vi"] if run["hhat"] == name]
    np.testing.assert_allclose(learned_table(samples_of(name)), table_of(recorded, task), atol=1e-9)


def test_with_exact_gaussians_the_reward_model_differs_from_the_codes() -> None:
    task = loop_maze()
    exact = learned_table(samples_of("random200"), "exact")
    difference = np.abs(exact - table_of(released()["random200"]["table"], task)).max()
    assert difference > 0.01


# --- a scripted run through the agents' step loop and credit -------------------------------
def drive_scripted_run(variant: str, config: LearnerConfig) -> tuple[Learner, list[FinishedStep]]:
    """The recorded run's steps (each shown when it started) and presses, fed to a learner
    that takes the recorded moves."""
    run = released()["path"][variant]
    task = loop_maze(episodic=variant == "epis")
    learner = Learner(task, config, seed=0)
    presses = sorted((double(t), double(v), on) for v, t, on in run["presses"])
    finished: list[FinishedStep] = []
    seq = 0
    for index, x, y, code_action, start in run["steps"]:
        shown = double(start)
        while seq < len(presses) and presses[seq][0] < shown:
            time, value, on_screen = presses[seq]
            seq += 1
            learner.press(seq, value, time, on_screen)
        decision = learner.act(task.state_of((x, y)), shown, forced=CODE_TO_OURS[code_action])
        assert decision.step == index
        finished += decision.finished
        learner.step_shown(index, shown)
    assert seq == len(presses)
    assert double(run["end_time"]) == double(run["steps"][-1][4])
    return learner, finished


@pytest.mark.parametrize("variant", ["epis", "cont"])
def test_a_scripted_run_learns_the_samples_and_the_table_of_the_released_code(
    variant: str,
) -> None:
    run = released()["path"][variant]
    learner, finished = drive_scripted_run(variant, LearnerConfig())
    ours = [(learner.task.cells[f.state], f.action, f.label) for f in finished]
    theirs = [((x, y), CODE_TO_OURS[a], double(label)) for x, y, a, label, *_ in run["learned"]]
    assert [o[:2] for o in ours] == [t[:2] for t in theirs]
    np.testing.assert_allclose([o[2] for o in ours], [t[2] for t in theirs], atol=1e-9)
    np.testing.assert_allclose(
        learner.reward_table(), table_of(run["table"], learner.task), atol=1e-9
    )


@pytest.mark.parametrize(
    ("variant", "full_credit_differs"),
    [
        ("epis", {21: (0.6, 1.6)}),  # the press 1.3 s into the move into the water
        ("cont", {20: (1.0, 1.4), 21: (1.0, 1.6)}),  # the press 0.3 s into it
    ],
)
def test_full_credit_differs_from_the_code_exactly_at_the_presses_it_lost(
    variant: str, full_credit_differs: dict[int, tuple[float, float]]
) -> None:
    _, as_run = drive_scripted_run(variant, LearnerConfig())
    _, full = drive_scripted_run(variant, LearnerConfig(episode_end_credit="full"))
    changed = {
        a.step: (round(a.label, 9), round(f.label, 9))
        for a, f in zip(as_run, full, strict=True)
        if abs(a.label - f.label) > 1e-9
    }
    assert changed == full_credit_differs


# --- value iteration ------------------------------------------------------------------------
def vi_runs() -> list[Any]:
    return [
        pytest.param(i, id=f"{run['hhat']}-{'cont' if run['cont'] else 'epis'}"
                     f"{'-pit' if run['pit'] else ''}-{double(run['gamma'])}")
        for i, run in enumerate(released()["vi"])
    ]  # fmt: skip


def greedy_sets(
    task: Task, config: LearnerConfig, planner: ValueIteration, H: FloatArray
) -> list[set[int]]:
    """Every state's greedy set by the learner's own tie rule."""
    learner = Learner(task, config, seed=0)
    learner.planner, learner.H = planner, H
    return [set(learner.greedy_actions(s)) for s in range(task.n_states)]


@pytest.mark.parametrize("index", range(45), ids=[p.id for p in vi_runs()])
def test_value_iteration_sweeps_as_the_released_code_swept(index: int) -> None:
    """V, Q and the greedy sets after 1, 40 and 80 sweeps from V = 0, and at the fixed point,
    with the code's sweep order and tie rule."""
    run = released()["vi"][index]
    task = loop_maze(episodic=not run["cont"], pit=run["pit"])
    assert [cell(c) for c in run["sweep_order"]] == [
        task.cells[s]
        for s in ValueIteration(task, 0.0, 40, sweep_interval_s=None, order="columns").order
    ]
    H = table_of(run["table"], task)
    gamma = double(run["gamma"])
    config = LearnerConfig(gamma=gamma)
    planner = ValueIteration(task, gamma, 40, sweep_interval_s=None, order="columns")
    swept = 0
    for snapshot in run["snapshots"]:
        planner.sweeps_per_step = snapshot["sweeps"] - swept
        planner.plan(H, task.start, H)  # no sweep interval: the count
        swept = snapshot["sweeps"]
        V = np.zeros(task.n_states)
        for pair, bits in zip(released()["states"], snapshot["V"], strict=True):
            V[task.state_of(cell(pair))] = double(bits)
        np.testing.assert_allclose(planner.V, V, atol=1e-9, rtol=0)
        Q = np.array([planner.action_values(H, s) for s in range(task.n_states)])
        np.testing.assert_allclose(Q, table_of(snapshot["Q"], task), atol=1e-9, rtol=0)
        theirs: list[set[int]] = [set() for _ in range(task.n_states)]
        for pair, greedy in zip(released()["states"], snapshot["greedy"], strict=True):
            theirs[task.state_of(cell(pair))] = {CODE_TO_OURS[a] for a in greedy}
        assert greedy_sets(task, config, planner, H) == theirs


def test_row_by_row_sweeps_reach_other_values_where_forty_do_not_converge() -> None:
    run = next(
        r
        for r in released()["vi"]
        if r["hhat"] == "random200" and r["cont"] and double(r["gamma"]) == 0.99
    )
    task = loop_maze()
    H = table_of(run["table"], task)
    after_40 = {}
    for order in ("columns", "rows"):
        planner = ValueIteration(task, 0.99, 40, sweep_interval_s=None, order=order)
        planner.plan(H, task.start, H)
        after_40[order] = planner.V
    assert np.abs(after_40["columns"] - after_40["rows"]).max() > 0.1


def test_exact_ties_are_not_the_papers_tolerance() -> None:
    """Ĥ of right and left at (2, 0) differ by 1e-12 (the ``neartie`` samples): the code's
    exact rule picks one, a tolerance of 1e-9 two."""
    run = next(r for r in released()["vi"] if r["hhat"] == "neartie" and double(r["gamma"]) == 0.0)
    task = loop_maze(episodic=not run["cont"])
    H = table_of(run["table"], task)
    planner = ValueIteration(task, 0.0, 1, sweep_interval_s=None, order="columns")
    planner.plan(H, task.start, H)
    state = task.state_of((2, 0))
    exact = greedy_sets(task, LearnerConfig(gamma=0.0), planner, H)[state]
    tolerant = greedy_sets(task, LearnerConfig(gamma=0.0, tie_tolerance=1e-9), planner, H)[state]
    assert (exact, tolerant) == ({3}, {2, 3})


# --- the clock of the sweeps, and aVI-TAMER's root -------------------------------------------
def test_sweeps_follow_the_schedule_forty_a_step_and_130_over_an_episode_end() -> None:
    task = loop_maze()
    learner = Learner(task, LearnerConfig(gamma=0.9), seed=0)
    backups_a_sweep = 29 * 4  # every state but the water
    below_water, up = task.state_of((5, 1)), 0
    assert learner.act(task.state_of((4, 1)), 0.0).td_updates == 40 * backups_a_sweep
    assert learner.act(below_water, 0.8, forced=up).td_updates == 130 * backups_a_sweep
    counted = replace(LearnerConfig(gamma=0.9), vi_sweep_interval_s=None, vi_sweep_order="rows")
    learner = Learner(task, counted, seed=0)
    assert learner.act(below_water, 0.0, forced=up).td_updates == 40 * 30 * 4


@pytest.mark.parametrize(("plan_from", "root"), [("acted-in", (4, 0)), ("next", (3, 0))])
def test_avi_plans_from_the_state_it_has_just_acted_in(plan_from: str, root: Cell) -> None:
    task = loop_maze()
    config = LearnerConfig(algorithm="avi", avi_plan_from=plan_from)  # type: ignore[arg-type]
    learner = Learner(task, config, seed=0)
    left = 2
    learner.act(task.start, 0.0, forced=left, plan=False)
    assert learner.pending_plan is not None
    assert task.cells[learner.pending_plan[0]] == root


def test_a_configuration_stored_before_these_choices_loads_as_it_ran() -> None:
    stored = LearnerConfig().to_dict()
    for name in (
        "rbf_exp",
        "vi_sweep_interval_s",
        "vi_sweep_order",
        "episode_end_credit",
        "avi_plan_from",
    ):
        del stored[name]
    stored["tie_tolerance"] = 1e-9  # what every configuration stored then says
    loaded = LearnerConfig.from_dict(stored)
    assert (loaded.rbf_exp, loaded.vi_sweep_interval_s, loaded.vi_sweep_order) == (
        "exact",
        None,
        "rows",
    )
    assert (loaded.episode_end_credit, loaded.avi_plan_from) == ("full", "next")
    assert LearnerConfig.from_dict(LearnerConfig().to_dict()) == LearnerConfig()
    defaults = LearnerConfig()
    assert (defaults.rbf_exp, defaults.vi_sweep_interval_s, defaults.vi_sweep_order) == (
        "fast",
        0.02,
        "columns",
    )
    assert (defaults.tie_tolerance, defaults.episode_end_credit, defaults.avi_plan_from) == (
        0.0,
        "as-run",
        "acted-in",
    )
