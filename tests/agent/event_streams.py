"""Random but realistic learner event sequences: a noisy browser clock and a noisy trainer."""

from __future__ import annotations

import numpy as np

from agent.gridworld import Task
from agent.learner import Learner
from agent.replay import ActionDue, KeyPress, LearnerEvent, RunEnded, Shown, Transcript, apply


def drive(
    learner: Learner, task: Task, steps: int, seed: int
) -> tuple[list[LearnerEvent], Transcript]:
    """Run ``learner`` for ``steps`` steps on a jittery schedule with pauses, late and
    reordered presses and missing "shown" reports; return the events fed and the outputs."""
    rng = np.random.default_rng(seed)
    events: list[LearnerEvent] = []
    transcript = Transcript()
    held: list[LearnerEvent] = []  # messages delayed past later ones
    state, now, seq = task.start, 10.0, 0

    def feed(event: LearnerEvent) -> None:
        events.append(event)
        apply(learner, event, transcript)

    for step in range(steps):
        feed(ActionDue(state, now if rng.random() < 0.9 else None))
        decision = transcript.decisions[-1]
        shown_at = now + float(rng.uniform(0.005, 0.05))
        shown = Shown(step, shown_at)
        if rng.random() < 0.1:
            held.append(shown)  # arrives after the presses it explains
        elif rng.random() > 0.02:
            feed(shown)  # 2 % are never reported
        duration = 0.8 if rng.random() > 0.03 else float(rng.uniform(2.0, 6.0))  # a pause
        for _ in range(int(rng.poisson(0.7))):
            seq += 1
            value = 1.0 if rng.random() < 0.7 else -1.0
            press = KeyPress(seq, value, shown_at + float(rng.uniform(0.0, duration)), step)
            if rng.random() < 0.15:
                held.append(press)
            else:
                feed(press)
        if held and rng.random() < 0.5:
            for event in rng.permutation(np.array(held, dtype=object)):
                feed(event)
            held.clear()
        state = task.position_after(state, decision.action)
        now += duration
    for event in held:
        feed(event)
    feed(RunEnded(now))
    return events, transcript
