"""``kermitbot simulate``: pilot a whole experiment with simulated trainers, into the database.

Each simulated participant is assigned by the live rule (``app.flow.balanced_choice``:
fewest active + completed, ties broken by the simulation's seeded generator), trained by a
trainer drawn from the named population, and written with the same row builders as live
sessions (``app.live.runs``), marked ``simulated``.
Only the training run is simulated: the control period and the practice session do not touch
the condition's learner, so they change nothing the analysis reads.

Reproducible: all randomness comes from ``--seed`` and all times are virtual (simulated
participant *i* starts at 2026-01-01 00:00 UTC + *i* hours, on a shared virtual clock that
is both the "server" and the "participant" timeline), so the same arguments write identical
rows into a fresh database.
"""

from __future__ import annotations

import base64
import hashlib
from collections.abc import Iterable
from dataclasses import dataclass, replace
from datetime import UTC, datetime
from functools import partial
from typing import Any

import numpy as np
from sqlalchemy import insert, select
from sqlalchemy.orm import Session

from agent.behaviours import TargetBehaviour
from agent.engine import RunSpec
from agent.events import Press as PressEvent
from agent.events import RunEnded, Shown, StepDue
from agent.presets import AnalysisWindow, get_preset
from agent.simulation import SimulatedSession, simulate_session
from agent.timing import StudyClock
from agent.trainers import Population, get_population
from kermitbot.simulation.batch import parallel_imap
from kermitbot.study.assignment import balanced_choice
from kermitbot.study.database import Database
from kermitbot.study.experiments import create_from_preset
from kermitbot.study.models import (
    Assignment,
    Condition,
    Credit,
    Experiment,
    Participant,
    Press,
    Run,
    SessionEvent,
    Step,
)
from kermitbot.study.press_keys import PressKeys
from kermitbot.study.rows import credit_rows, press_row, step_row

SIMULATION_EPOCH = datetime(2026, 1, 1, tzinfo=UTC)
NETWORK_DELAY = 0.02  # virtual seconds from a press to the server, for server_time columns

STUDY_KEYS = PressKeys()
"""What a simulated trainer's presses are stored as: the study's keys."""


class SimulationError(ValueError):
    pass


@dataclass
class ConditionSummary:
    name: str
    participants: int
    goals: list[int]
    successes: int
    window: AnalysisWindow


def default_slug(preset: str, population: str, seed: int) -> str:
    return f"sim-{preset}-{population.replace(':', '-')}-s{seed}"


def at(seconds: float) -> datetime:
    return datetime.fromtimestamp(seconds, UTC)


def draw_index(rng: np.random.Generator, n: int) -> int:
    return int(rng.integers(n))


def simulate_experiment(
    db: Database,
    preset: str,
    per_condition: int,
    population_name: str,
    seed: int,
    slug: str | None = None,
    progress: bool = True,
    workers: int | None = None,
    map_text: tuple[str, str] | None = None,
    behaviour: TargetBehaviour | None = None,
    population: Population | None = None,
) -> tuple[str, list[ConditionSummary]]:
    get_preset(preset)
    if population is None:  # a built-in one; fitted ones come resolved (analysis.populations)
        try:
            population = get_population(population_name)
        except KeyError as error:
            raise SimulationError(str(error.args[0])) from error
    slug = slug or default_slug(preset, population_name, seed)
    children = np.random.SeedSequence(seed).spawn(
        1 + per_condition * len(get_preset(preset).conditions)
    )
    setup_rng = np.random.default_rng(children[0])
    with db.transaction() as session:
        if session.scalar(select(Experiment).where(Experiment.slug == slug)) is not None:
            raise SimulationError(
                f"experiment {slug!r} exists already; choose another --slug or --seed"
            )
        experiment = create_from_preset(
            session,
            preset,
            slug,
            map_text=map_text,
            behaviour=behaviour,
            name=f"Simulation of {preset} ({population_name}, seed {seed})",
            completion_code=f"SIM{int(setup_rng.integers(16**6)):06X}",
        )
        experiment.created_at = SIMULATION_EPOCH
        experiment.status = "closed"
        experiment.settings = {
            **experiment.settings,
            "simulated": {
                "population": population_name,
                "seed": seed,
                "per_condition": per_condition,
            },
        }
        conditions = list(experiment.conditions)
        experiment_id = experiment.id
    counts = {c.name: 0 for c in conditions}
    # Assignment is sequential (each depends on the counts so far) and cheap; the sessions
    # are simulated on every core, each continuing its participant's own generator, and
    # written in order, so the rows are the same on any number of processes.
    plan: list[tuple[Condition, dict[str, Any]]] = []
    jobs: list[ParticipantJob] = []
    for i in range(len(children) - 1):
        rng = np.random.default_rng(children[i + 1])
        condition, candidates = balanced_choice(conditions, counts, partial(draw_index, rng))
        plan.append(
            (condition, {"counts": dict(counts), "candidates": [c.name for c in candidates]})
        )
        counts[condition.name] += 1
        start = SIMULATION_EPOCH.timestamp() + 3600.0 * i
        jobs.append(
            ParticipantJob(condition.run_spec, population, dict(rng.bit_generator.state), start)
        )
    results: Iterable[tuple[SimulatedSession, dict[str, Any]]] = parallel_imap(
        simulate_participant, jobs, workers
    )
    if progress:
        from tqdm import tqdm

        results = tqdm(results, total=len(jobs), desc=f"simulating {slug}", unit="session")
    goals: dict[str, list[int]] = {c.name: [] for c in conditions}
    successes = dict.fromkeys(counts, 0)
    window = get_preset(preset).analysis
    for i, ((condition, decision), (result, state)) in enumerate(zip(plan, results, strict=True)):
        rng = generator_at(state)
        with db.transaction() as session:
            write_session(
                session, experiment_id, condition, i, result, population, seed, decision, rng
            )
        goals[condition.name].append(result.engine.goals)
        finished = window.episodes_finished([s.goal for s in result.steps])
        successes[condition.name] += finished >= window.threshold
    summaries = [
        ConditionSummary(c.name, counts[c.name], goals[c.name], successes[c.name], window)
        for c in conditions
    ]
    return slug, summaries


@dataclass(frozen=True)
class ParticipantJob:
    """One simulated participant's session, from the point their generator has reached
    after assignment."""

    run_spec: dict[str, Any]
    population: Population
    rng_state: dict[str, Any]
    start: float


def generator_at(state: dict[str, Any]) -> np.random.Generator:
    rng = np.random.Generator(np.random.PCG64(0))
    rng.bit_generator.state = state
    return rng


def simulate_participant(job: ParticipantJob) -> tuple[SimulatedSession, dict[str, Any]]:
    """The session, and the participant's generator state after it (for writing its rows)."""
    rng = generator_at(job.rng_state)
    profile = job.population.draw(rng)
    engine_seed = int(rng.integers(2**31))
    result = simulate_session(
        RunSpec.from_dict(job.run_spec), engine_seed, profile, rng, start_time=job.start
    )
    return result, dict(rng.bit_generator.state)


def simulated_worker_hash(worker_id: str) -> str:
    """Simulated workers are not secret; a fixed key keeps the rows reproducible."""
    return hashlib.sha256(f"simulated:{worker_id}".encode()).hexdigest()


def write_session(
    session: Session,
    experiment_id: int,
    condition: Condition,
    index: int,
    result: SimulatedSession,
    population: Population,
    seed: int,
    decision: dict[str, Any],
    rng: np.random.Generator,
) -> None:
    start, end = result.start_time, result.end_time
    worker_id = f"sim-{index:05d}"
    participant = Participant(
        token=base64.urlsafe_b64encode(rng.bytes(24)).decode(),
        experiment_id=experiment_id,
        condition_id=condition.id,
        platform="simulated",
        worker_id=worker_id,
        worker_hash=simulated_worker_hash(worker_id),
        url_params={
            "population": population.name,
            "profile": result.profile.name,
            "seed": seed,
            "index": index,
        },
        user_agent="kermitbot-simulator/1",
        stage="complete",
        simulated=True,
        created_at=at(start - 300),
        consented_at=at(start - 290),
        completed_at=at(end + 60),
        last_seen_at=at(end + 60),
    )
    session.add(participant)
    session.flush()
    session.add(
        Assignment(
            participant_id=participant.id,
            experiment_id=experiment_id,
            condition_id=condition.id,
            counts=decision["counts"],
            candidates=decision["candidates"],
            seed=int(rng.integers(2**31)),
            created_at=at(start - 5),
        )
    )
    engine = result.engine
    finished = result.finished
    assert finished is not None
    run = Run(
        participant_id=participant.id,
        condition_id=condition.id,
        phase="training",
        seed=engine.seed,
        run_spec=replace(
            RunSpec.from_dict(condition.run_spec), timing=StudyClock(result.step_s, result.pause_s)
        ).to_dict(),
        started_at=at(start),
        ended_at=at(end),
        end_reason=finished.reason,
        steps=finished.steps,
        goals=finished.goals,
        end_participant_time=end,
        final_snapshot=engine.learner.snapshot(),
    )
    session.add(run)
    session.flush()
    steps, presses = logged_rows(run.id, result)
    session.execute(insert(Step), steps)
    if presses:
        session.execute(insert(Press), presses)
    finished_steps = (*(f for s in result.steps for f in s.finished), *finished.finished)
    credits = credit_rows(run.id, finished_steps)
    if credits:
        session.execute(insert(Credit), credits)
    for kind, t, detail in (
        ("run-opened", start, {"phase": "training"}),
        ("run-ended", end, {"reason": finished.reason}),
    ):
        session.add(
            SessionEvent(
                participant_id=participant.id,
                run_id=run.id,
                kind=kind,
                server_time=t,
                detail=detail,
            )
        )


def logged_rows(
    run_id: int, result: SimulatedSession
) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """Step and press rows with the ordinals a live server would have given them."""
    steps: list[dict[str, Any]] = []
    presses: list[dict[str, Any]] = []
    ordinal = 0
    for event in result.events:
        if isinstance(event, StepDue):
            step = result.steps[len(steps)]
            row = step_row(run_id, step, ordinal, server_time=float(event.now or 0.0))
            row.update(shown_time=None, shown_server_time=None, shown_ordinal=None)
            steps.append(row)
        elif isinstance(event, Shown):
            steps[event.step].update(
                shown_time=event.time,
                shown_server_time=event.time + NETWORK_DELAY,
                shown_ordinal=ordinal,
            )
        elif isinstance(event, PressEvent):
            presses.append(
                press_row(
                    run_id,
                    seq=event.seq,
                    value=event.value,
                    key=STUDY_KEYS.reward_label if event.value > 0 else STUDY_KEYS.punish_label,
                    code=STUDY_KEYS.reward if event.value > 0 else STUDY_KEYS.punish,
                    participant_time=event.time,
                    step_on_screen=event.step_on_screen,
                    auto_repeat=False,
                    ordinal=ordinal,
                    server_time=event.time + NETWORK_DELAY,
                )
            )
        elif isinstance(event, RunEnded):
            continue
        ordinal += 1
    return steps, presses
