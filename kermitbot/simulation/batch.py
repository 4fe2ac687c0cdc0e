"""Many simulated sessions at once, on every core, returned as what the analysis measures.

Calibration, replication and power planning all need thousands of simulated sessions and
nothing but what the analysis reads of them, so a session here comes back as a
``SessionOutcome`` (its steps' goal and pit flags, its presses, its final Ĥ) instead of
rows in a database. Each session is seeded by its own ``SeedSequence``: the outcome of a job
does not depend on which process ran it or in what order, so results are the same on one
core or many.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager
from contextvars import ContextVar
from dataclasses import dataclass
from multiprocessing import get_context
from typing import Any, TypeVar

import numpy as np

from agent.engine import RunSpec
from agent.events import Press
from agent.posttraining import has_positive_circuit
from agent.simulation import simulate_session
from agent.trainers import Population, TrainerProfile

T = TypeVar("T")
R = TypeVar("R")


@dataclass(frozen=True)
class SessionJob:
    """One simulated participant: a condition's run, a trainer drawn from ``population``."""

    condition: str
    run_spec: dict[str, Any]
    population: Population
    seed: np.random.SeedSequence
    gamma: float | None = None


@dataclass(frozen=True)
class SessionOutcome:
    condition: str
    gamma: float | None
    profile: TrainerProfile
    run_spec: dict[str, Any]
    goals: tuple[bool, ...]
    pits: tuple[bool, ...]
    td_updates: tuple[int, ...]
    presses: tuple[tuple[float, int], ...]
    """(value, step on screen) of every press."""
    end_reason: str
    positive_circuit: bool
    """Does the final Ĥ have a net-positive circuit reachable from the start (001)?"""

    @property
    def steps(self) -> int:
        return len(self.goals)


def run_job(job: SessionJob) -> SessionOutcome:
    rng = np.random.default_rng(job.seed)
    profile = job.population.draw(rng)
    engine_seed = int(rng.integers(2**31))
    result = simulate_session(RunSpec.from_dict(job.run_spec), engine_seed, profile, rng)
    engine = result.engine
    finished = result.finished
    assert finished is not None
    return SessionOutcome(
        condition=job.condition,
        gamma=job.gamma,
        profile=profile,
        run_spec=job.run_spec,
        goals=tuple(s.goal for s in result.steps),
        pits=tuple(s.pit for s in result.steps),
        td_updates=tuple(s.td_updates for s in result.steps),
        presses=tuple((e.value, e.step_on_screen) for e in result.events if isinstance(e, Press)),
        end_reason=finished.reason,
        positive_circuit=has_positive_circuit(engine.task, engine.learner.reward_table()),
    )


def default_workers() -> int:
    return max(1, min(os.cpu_count() or 1, 8))


def parallel_map(
    work: Callable[[T], R],
    items: Sequence[T],
    workers: int | None = None,
    progress: Callable[[Iterable[R], int], Iterable[R]] | None = None,
) -> list[R]:
    """``[work(i) for i in items]`` on ``workers`` processes, in order."""
    results = parallel_imap(work, items, workers)
    return list(progress(results, len(items)) if progress else results)


SCHEDULER: ContextVar[str | None] = ContextVar("kermitbot_dask_scheduler", default=None)
"""The Dask scheduler batches run on, while ``on_scheduler`` says so."""


@contextmanager
def on_scheduler(address: str | None) -> Iterator[None]:
    """Within this block, batches run on the Dask distributed scheduler at ``address``
    (``tcp://HOST:8786``) instead of this machine's processes: its workers need this
    installation of Kermitbot (``pip install 'kermitbot[cluster]'``). Each session is seeded
    by its own ``SeedSequence``, so the results are the local pool's, whatever worker runs
    what. ``None``: the local pool, as outside the block."""
    token = SCHEDULER.set(address)
    try:
        yield
    finally:
        SCHEDULER.reset(token)


def _run_chunk(work: Callable[[T], R], chunk: Sequence[T]) -> list[R]:
    return [work(item) for item in chunk]


def dask_imap(work: Callable[[T], R], items: Sequence[T], address: str) -> Iterator[R]:
    """``work(i)`` for each item on the cluster at ``address``, in order, in chunks of a
    few items (a task costs the scheduler about a millisecond)."""
    try:
        from distributed import Client
    except ImportError as error:
        raise RuntimeError(
            "a Dask scheduler needs the distributed package: pip install 'kermitbot[cluster]'"
        ) from error
    with Client(address) as client:  # type: ignore[no-untyped-call]
        workers = max(1, sum(client.nthreads().values()))
        size = max(1, min(8, math.ceil(len(items) / (workers * 8))))
        chunks = [items[i : i + size] for i in range(0, len(items), size)]
        futures = client.map(_run_chunk, [work] * len(chunks), chunks, pure=False)
        try:
            for future in futures:
                yield from future.result()
        finally:  # a consumer that stops early leaves nothing running
            client.cancel(futures)


def parallel_imap(
    work: Callable[[T], R], items: Sequence[T], workers: int | None = None
) -> Iterator[R]:
    """``work(i)`` for each item on ``workers`` processes (or the Dask scheduler of
    ``on_scheduler``), yielded in order as they come."""
    address = SCHEDULER.get()
    if address is not None and len(items) > 1:
        yield from dask_imap(work, items, address)
        return
    workers = default_workers() if workers is None else workers
    if workers <= 1 or len(items) <= 1:
        yield from map(work, items)
        return
    chunk = max(1, min(8, math.ceil(len(items) / (workers * 8))))
    pool = ProcessPoolExecutor(workers, mp_context=get_context("fork"))
    try:
        yield from pool.map(work, items, chunksize=chunk)
    finally:  # a consumer that stops early does not wait for the rest
        pool.shutdown(wait=True, cancel_futures=True)


def run_jobs(
    jobs: Sequence[SessionJob], workers: int | None = None, desc: str | None = None
) -> list[SessionOutcome]:
    """Every job's outcome, in the jobs' order; a progress bar when ``desc`` is given."""
    progress = None
    if desc is not None:
        from tqdm import tqdm

        def progress(items: Iterable[SessionOutcome], total: int) -> Iterable[SessionOutcome]:
            bar: Iterable[SessionOutcome] = tqdm(items, total=total, desc=desc, unit="session")
            return bar

    # The longest jobs first, so that no core is left with a long one at the end.
    order = sorted(range(len(jobs)), key=lambda i: -expected_cost(jobs[i]))
    done = parallel_map(run_job, [jobs[i] for i in order], workers, progress)
    outcomes: list[SessionOutcome | None] = [None] * len(jobs)
    for i, outcome in zip(order, done, strict=True):
        outcomes[i] = outcome
    return [o for o in outcomes if o is not None]


def expected_cost(job: SessionJob) -> float:
    """Relative cost: steps at most, aVI-TAMER's planning about ten times VI-TAMER's."""
    spec = RunSpec.from_dict(job.run_spec)
    return spec.stop.max_steps * (10.0 if spec.learner.algorithm == "avi" else 1.0)
