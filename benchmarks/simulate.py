"""Simulation speed: sessions per second on one core and on every core, and the wall time
of simulating a whole experiment into a fresh SQLite database.

Run: ``python benchmarks/simulate.py [--preset continuing-task] [--per-condition 25]``.
Prints sessions per second of ``kermitbot.simulation.batch`` (what calibration,
replication and power planning run) on 1 process and on ``--workers`` processes, the time
for the agent and trainer work alone, and for ``kermitbot simulate`` with every row written.

``python benchmarks/simulate.py --replication [--seeds 1]``: one seed of the replication
(``kermitbot replicate``), preset by preset on one process, and how much of it the
aVI-TAMER planning kernel took: the part no faster Python around the kernel can remove.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from agent.presets import get_preset
from agent.simulation import simulate_session
from agent.trainers import get_population
from kermitbot.simulation.batch import SessionJob, default_workers, run_jobs
from kermitbot.simulation.study import simulate_experiment
from kermitbot.study.database import Database, upgrade_schema


def replication_floor(population_name: str, seeds: int) -> None:
    """Seconds of one process for ``seeds`` seeds of each preset's replication, and those
    spent in the aVI-TAMER planning kernel (``uct_planning``, timed around each call)."""
    from unittest import mock

    import agent.planners.uct as uct
    from agent.planners.kernels import uct_planning as kernel
    from analysis.papers import PAPER_RESULTS
    from analysis.replication import replicate

    population = get_population(population_name)
    replicate(population, 1, presets=("local-bias",), workers=1, progress=False)  # compiled
    in_kernel = [0.0]

    def timed(*args: object) -> object:
        began = time.perf_counter()
        try:
            return kernel(*args)
        finally:
            in_kernel[0] += time.perf_counter() - began

    total = planning = 0.0
    with mock.patch.object(uct, "uct_planning", timed):  # the planner's own reference
        for preset in PAPER_RESULTS:
            in_kernel[0] = 0.0
            began = time.perf_counter()
            replicate(population, seeds, presets=(preset,), workers=1, progress=False)
            elapsed = time.perf_counter() - began
            total, planning = total + elapsed, planning + in_kernel[0]
            print(f"{preset:18s} {elapsed:6.1f} s, {in_kernel[0]:6.1f} s of it planning aVI-TAMER")
    print(
        f"all presets: {total:.1f} s a seed on one process, {planning:.1f} s of it in the"
        f" planning kernel ({100 * planning / total:.0f} %)"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="continuing-task")
    parser.add_argument("--per-condition", type=int, default=25)
    parser.add_argument("--population", default="crowd")
    parser.add_argument("--workers", type=int, default=default_workers())
    parser.add_argument("--replication", action="store_true")
    parser.add_argument("--seeds", type=int, default=1)
    args = parser.parse_args()
    if args.replication:
        replication_floor(args.population, args.seeds)
        return
    preset = get_preset(args.preset)
    population = get_population(args.population)
    sessions = args.per_condition * len(preset.conditions)

    began = time.perf_counter()
    steps = 0
    for i in range(sessions):
        rng = np.random.default_rng(i)
        condition = preset.conditions[i % len(preset.conditions)]
        steps += simulate_session(condition.run, i, population.draw(rng), rng).engine.steps
    engine_s = time.perf_counter() - began
    print(f"{args.preset}: {sessions} sessions, {steps} steps")
    print(
        f"  engine + trainers only : {engine_s:6.2f} s ({1e6 * engine_s / steps:.0f} µs per step)"
    )

    jobs = [
        SessionJob(c.name, c.run.to_dict(), population, sequence, c.run.learner.gamma)
        for c, sequence in zip(
            (preset.conditions[i % len(preset.conditions)] for i in range(sessions)),
            np.random.SeedSequence(0).spawn(sessions),
            strict=True,
        )
    ]
    for workers in sorted({1, args.workers}):
        began = time.perf_counter()
        run_jobs(jobs, workers)
        elapsed = time.perf_counter() - began
        print(
            f"  kermitbot.simulation.batch, {workers} process(es):"
            f" {sessions / elapsed:7.1f} sessions/s"
        )

    with tempfile.TemporaryDirectory() as folder:
        url = f"sqlite:///{Path(folder) / 'bench.db'}"
        upgrade_schema(url)
        db = Database(url)
        began = time.perf_counter()
        simulate_experiment(
            db, args.preset, args.per_condition, args.population, seed=0, progress=False
        )
        total_s = time.perf_counter() - began
        db.dispose()
    print(f"  whole simulate, SQLite : {total_s:6.2f} s (target < 60 s)")


if __name__ == "__main__":
    main()
