"""The participant's side in each browser engine, at the study's own pace (800 ms steps): a
participant drives, trains 60 steps pressing the trainer keys about every 0.6 s, and the page
is watched frame by frame. Per engine (and, in Chromium, with the CPU throttled ×4 and ×6, as
on a slow laptop), from the page and the database:

* **presses**: sent by the page / stored (each stored once); lost = sent − stored;
* **drawn interval**: between consecutive steps' ``shown_time`` (the interval after a move
  into the water is longer by design and left out): median, and the 99th percentile of its
  deviation from 800 ms;
* **press to feedback**: from a trainer key's keydown (``event.timeStamp``) to the end of the
  frame that first shows its feedback (the first task after that frame's rendering): median
  and 95th percentile;
* **robot first seen**: the frame at which the robot is first painted in its new cell,
  against the step's ``shown_time`` (``kermitbot.harness.journeys.FRAME_PROBE``): the largest
  lateness over every move, in ms and in frames;
* **frame period**: what the page measured and reported (``display`` event).

Run: ``python benchmarks/browsers.py [--engines chromium firefox webkit] [--throttle 4 6]
[--steps 60]``; prints a Markdown table (and ``--json PATH`` writes the figures).
"""

from __future__ import annotations

import argparse
import itertools
import json
import statistics
import tempfile
from pathlib import Path
from typing import Any

from sqlalchemy import select

from agent.config import LearnerConfig
from agent.engine import RunSpec, StopRule
from agent.gridworld import TaskSpec
from agent.presets import ConditionSpec
from app.main import prepare_database
from app.settings import Settings
from kermitbot.harness.engines import ChromiumPage, EnginePage, open_page
from kermitbot.harness.journeys import (
    FEEDBACK_MS,
    FRAME_PROBE,
    FRAMES,
    PRESS_PROBE,
    RECORD_SENT,
    SENT_PRESSES,
    begin_practice_training,
    first_seen_in_new_cell,
    run_end_shown,
    train_to_move,
)
from kermitbot.harness.live_server import live_server
from kermitbot.study.database import Database
from kermitbot.study.experiments import create_experiment
from kermitbot.study.models import Participant, Press, Run, SessionEvent, Step

STEP_S = 0.8


def study(folder: Path, steps: int) -> str:
    url = f"sqlite:///{folder / 'browsers.db'}"
    db = prepare_database(Settings(database_url=url))
    with db.transaction() as session:
        condition = ConditionSpec(
            "vi-0.99", RunSpec(TaskSpec(), LearnerConfig(gamma=0.99), StopRule(steps, 50))
        )
        create_experiment(session, "bench", [condition], name="Browsers", completion_code="OK")
    db.dispose()
    return url


def percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, round(q * (len(ordered) - 1)))]


def one_participant(page: EnginePage, base: str, url: str, name: str) -> dict[str, Any]:
    link = f"{base}/study/bench?PROLIFIC_PID={name}"
    begin_practice_training(page, link, FRAME_PROBE, PRESS_PROBE, RECORD_SENT)
    page.wait_for_text("#overlay-title", "Training", seconds=60)
    page.click("#start")
    train_to_move(page, lambda: run_end_shown(page))
    feedback = [float(ms) for ms in page.evaluate(FEEDBACK_MS)]
    frames = page.evaluate(FRAMES)
    page.wait_until(lambda: page.shows("textarea[name=strategy]"), "no survey")
    sent = {int(seq) for seq in page.evaluate(SENT_PRESSES)}
    db = Database(url)
    try:
        with db.session() as session:
            run = session.scalars(
                select(Run)
                .join(Participant, Participant.id == Run.participant_id)
                .where(Participant.prolific_pid == name, Run.phase == "training")
            ).one()
            stored = session.scalars(select(Press.seq).where(Press.run_id == run.id)).all()
            steps = session.execute(
                select(
                    Step.index.label("step"),
                    Step.shown_time,
                    Step.x,
                    Step.y,
                    Step.next_x,
                    Step.next_y,
                    Step.goal,
                )
                .where(Step.run_id == run.id)
                .order_by(Step.index)
            ).all()
            display = session.scalar(
                select(SessionEvent.detail).where(
                    SessionEvent.run_id == run.id, SessionEvent.kind == "display"
                )
            )
    finally:
        db.dispose()
    intervals = [
        b.shown_time - a.shown_time
        for a, b in itertools.pairwise(steps)
        if a.shown_time is not None and b.shown_time is not None and not a.goal
    ]
    moves = [
        (s.step, s.shown_time, s.x, s.y, s.next_x, s.next_y)
        for s in steps
        if s.shown_time is not None
    ]
    seen = first_seen_in_new_cell(frames, moves)
    late = [s.late_s for s in seen if s.late_s is not None]
    return {
        "sent": len(sent),
        "stored": len(stored),
        "stored_once": len(stored) == len(set(stored)),
        "lost": len(sent - set(stored)),
        "steps": len(steps),
        "shown": sum(s.shown_time is not None for s in steps),
        "interval_median_ms": 1000 * statistics.median(intervals),
        "interval_p99_deviation_ms": 1000 * percentile([abs(i - STEP_S) for i in intervals], 0.99),
        "feedback_median_ms": statistics.median(feedback),
        "feedback_p95_ms": percentile(feedback, 0.95),
        "moves_watched": len(seen),
        "never_seen": sum(s.late_s is None for s in seen),
        "first_seen_late_max_ms": 1000 * max(late) if late else None,
        "first_seen_late_max_frames": max(late) / seen[0].frame_period if late else None,
        "frames_sampled": len(frames),
        "frame_period_ms": display["frame_period_ms"] if display else None,
    }


def first_seen(r: dict[str, Any]) -> str:
    if r["first_seen_late_max_ms"] is None:
        return f"not seen in {r['never_seen']} of {r['moves_watched']} moves"
    return (
        f"+{r['first_seen_late_max_ms']:.1f} ms ({r['first_seen_late_max_frames']:.1f} frames)"
        f" over {r['moves_watched']} moves, {r['never_seen']} never seen"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--engines", nargs="+", default=["chromium", "firefox", "webkit"])
    parser.add_argument("--throttle", nargs="*", type=float, default=[4, 6])
    parser.add_argument("--steps", type=int, default=60)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    runs = [(engine, 1.0) for engine in args.engines]
    if "chromium" in args.engines:
        runs += [("chromium", rate) for rate in args.throttle]
    results = []
    with tempfile.TemporaryDirectory() as folder:
        url = study(Path(folder), args.steps)
        with live_server(url, practice_steps="6") as base:
            for number, (engine, rate) in enumerate(runs):
                with open_page(engine) as page:
                    if rate != 1.0:
                        assert isinstance(page, ChromiumPage)
                        page.throttle_cpu(rate)
                    figures = one_participant(page, base, url, f"bench-{number}")
                results.append({"engine": engine, "cpu_throttle": rate, **figures})
                print(json.dumps(results[-1]), flush=True)
    header = (
        "| engine | CPU | presses sent / stored (lost) | steps shown | drawn interval median"
        " (p99 deviation) | press to feedback median (p95) | robot first seen vs shown_time"
        " (worst move) | frame period |"
    )
    print(header)
    print("|" + "---|" * 8)
    for r in results:
        print(
            f"| {r['engine']} | ×{r['cpu_throttle']:g} | {r['sent']} / {r['stored']} ({r['lost']})"
            f" | {r['shown']} of {r['steps']} | {r['interval_median_ms']:.0f} ms"
            f" ({r['interval_p99_deviation_ms']:.0f} ms) | {r['feedback_median_ms']:.0f} ms"
            f" ({r['feedback_p95_ms']:.0f} ms) | {first_seen(r)}"
            f" | {r['frame_period_ms']} ms |"
        )
    if args.json:
        args.json.write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
