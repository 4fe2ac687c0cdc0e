"""Microseconds per agent step (credit + Ĥ update + planning + action), Loop-Maze and big maze.

Run: ``python benchmarks/agent_step.py [--steps N]``. Prints median and p99 per planner at
its default budget, and aVI-TAMER at the study's median 589 and the default 1,000 planning
trajectories (of depth 40) per step, continuing and episodic. Each step feeds
the learner what a live session would: the action due, the "shown" report, and a key press
on about half the steps. The k-NN Ĥ's cost grows with its samples (one per credited step):
its figures are over the benchmark's steps, more than a study's 450.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from agent.config import LearnerConfig
from agent.gridworld import TaskSpec, make_task
from agent.learner import Learner
from agent.presets import BIG_MAZE_RBF_WIDTH

BIG_MAZE_VI = LearnerConfig(algorithm="vi", rbf_width=BIG_MAZE_RBF_WIDTH)
BIG_MAZE_AVI = LearnerConfig(algorithm="avi", rbf_width=BIG_MAZE_RBF_WIDTH)
CASES: list[tuple[str, LearnerConfig, TaskSpec]] = [
    ("VI-TAMER (40 sweeps = 4,640 backups)", LearnerConfig(algorithm="vi", gamma=0.99), TaskSpec()),
    ("TAMER (VI, gamma 0)", LearnerConfig(algorithm="vi", gamma=0.0), TaskSpec()),
    ("RVI-TAMER (40 sweeps)", LearnerConfig(algorithm="rvi"), TaskSpec()),
    (
        "aVI-TAMER (589 trajectories)",
        LearnerConfig(algorithm="avi", avi_trajectories_per_step=589),
        TaskSpec(),
    ),
    ("aVI-TAMER (1,000 trajectories)", LearnerConfig(algorithm="avi"), TaskSpec()),
    ("aVI-TAMER episodic (1,000 traj.)", LearnerConfig(algorithm="avi"), TaskSpec(episodic=True)),
    ("TAMER on the k-NN Ĥ (gamma 0)", LearnerConfig(gamma=0.0, reward_model="knn"), TaskSpec()),
    ("VI-TAMER on the k-NN Ĥ", LearnerConfig(reward_model="knn"), TaskSpec()),
    ("VI-TAMER, big maze (35,840 backups)", BIG_MAZE_VI, TaskSpec(map_name="big_maze")),
    ("aVI-TAMER, big maze (1,000 traj.)", BIG_MAZE_AVI, TaskSpec(map_name="big_maze")),
]


def measure(config: LearnerConfig, spec: TaskSpec, steps: int, seed: int = 0) -> np.ndarray:
    task = make_task(spec)
    learner = Learner(task, config, seed)
    rng = np.random.default_rng(seed)
    state, now, seq = task.start, 0.0, 0
    timings = np.empty(steps)
    for k in range(steps + 50):  # the first 50 warm the JIT and caches
        began = time.perf_counter()
        decision = learner.act(state, now)
        learner.step_shown(k, now + 0.01)
        if rng.random() < 0.5:
            seq += 1
            learner.press(seq, 1.0 if rng.random() < 0.7 else -1.0, now + rng.uniform(0, 0.8), k)
        elapsed = time.perf_counter() - began
        if k >= 50:
            timings[k - 50] = elapsed * 1e6
        state = task.position_after(state, decision.action)
        now += 0.8
    return timings


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=3000)
    args = parser.parse_args()
    print(f"{'planner':40} {'median µs':>10} {'p99 µs':>10}   ({args.steps} steps each)")
    for name, config, spec in CASES:
        t = measure(config, spec, args.steps)
        print(f"{name:40} {np.median(t):10.1f} {np.percentile(t, 99):10.1f}")


if __name__ == "__main__":
    main()
