"""The post-training tests' cost (``analysis report``'s off-path and blocked-path tests) for
agents that plan as they walk: aVI-TAMER (1,000 trajectories a step) and RVI-TAMER.

Run: ``python benchmarks/posttraining.py [--agents 20]``. Simulates ``--agents`` trainers of
the crowd population in each of local-bias's aVI-TAMER conditions, and an RVI-TAMER one on
the continuing task, then times every trained agent's eleven walks (ten off-path starts and the
blocked path); prints, per condition, the seconds in all and per agent, and the walks that
failed (a failing walk costs most: up to 99 steps of planning).
"""

from __future__ import annotations

import argparse
import statistics
import time
from dataclasses import replace

import numpy as np

from agent.config import LearnerConfig
from agent.engine import RunSpec
from agent.posttraining import TrainedAgent, blocked_path_test, off_path_test
from agent.presets import get_preset
from agent.simulation import simulate_session
from agent.trainers import get_population


def conditions() -> list[tuple[str, RunSpec]]:
    local_bias = [
        (c.name, c.run) for c in get_preset("local-bias").conditions if c.algorithm == "avi"
    ]
    vi = get_preset("local-bias").conditions[0].run
    return [*local_bias, ("RVI-cont", replace(vi, learner=LearnerConfig(algorithm="rvi")))]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--agents", type=int, default=20, help="trained agents per condition")
    args = parser.parse_args()
    population = get_population("crowd")
    print("condition   agents   seconds   per agent (median / max)   walks failed")
    for name, spec in conditions():
        seconds: list[float] = []
        failed = 0
        for seed in range(args.agents):
            rng = np.random.default_rng(seed)
            profile = population.draw(rng)
            session = simulate_session(spec, seed, profile, rng)
            agent = TrainedAgent.from_snapshot(session.engine.snapshot())
            began = time.perf_counter()
            off = off_path_test(agent)
            blocked = blocked_path_test(agent)
            seconds.append(time.perf_counter() - began)
            failed += sum(v is None for v in off.values()) + (blocked is None)
        print(
            f"{name:10s} {len(seconds):7d} {sum(seconds):9.2f}"
            f"   {statistics.median(seconds):8.3f} / {max(seconds):.3f} s"
            f"   {failed:7d} of {11 * len(seconds)}"
        )


if __name__ == "__main__":
    main()
