"""A batch on a Dask distributed cluster (a ``LocalCluster`` of two worker processes here)
gives exactly what the local process pool gives for the same seeds."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from distributed import LocalCluster

from agent.config import LearnerConfig
from agent.engine import RunSpec, StopRule
from agent.gridworld import TaskSpec
from agent.trainers import get_population
from kermitbot.cli.main import main
from kermitbot.simulation.batch import SessionJob, on_scheduler, parallel_imap, run_jobs

from .test_study import dump

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def scheduler() -> Iterator[str]:
    cluster = LocalCluster(  # type: ignore[no-untyped-call]
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    )
    with cluster:
        yield cluster.scheduler_address


def jobs(count: int) -> list[SessionJob]:
    crowd = get_population("crowd")
    runs = [
        RunSpec(TaskSpec(), LearnerConfig(gamma=gamma), StopRule(150, None)).to_dict()
        for gamma in (0.0, 0.99)
    ]
    seeds = np.random.SeedSequence(42).spawn(count)
    return [SessionJob(f"c{i % 2}", runs[i % 2], crowd, s) for i, s in enumerate(seeds)]


def test_sessions_on_the_cluster_equal_the_local_pools(scheduler: str) -> None:
    batch = jobs(12)
    local = run_jobs(batch, workers=2)
    with on_scheduler(scheduler):
        remote = run_jobs(batch, workers=2)
    assert remote == local
    assert len({o.presses for o in local}) == len(local)  # twelve different sessions


def test_results_come_back_in_order_and_a_consumer_may_stop_early(scheduler: str) -> None:
    with on_scheduler(scheduler):
        assert list(parallel_imap(abs, list(range(-20, 0)))) == list(range(20, 0, -1))
        first = next(iter(parallel_imap(abs, list(range(-50, 0)))))
    assert first == 50


def test_the_simulate_command_writes_the_same_rows_on_the_cluster(
    scheduler: str, tmp_path: Path
) -> None:
    urls = [f"sqlite:///{tmp_path / name}" for name in ("pool.db", "cluster.db")]
    args = ["simulate", "--preset", "local-bias", "--per-condition", "2", "--seed", "7", "--quiet"]
    assert main([*args, "--db", urls[0], "--workers", "2"]) == 0
    assert main([*args, "--db", urls[1], "--scheduler", scheduler]) == 0
    pool, cluster = (dump(u) for u in urls)
    assert pool == cluster and len(pool["steps"]) > 1000
