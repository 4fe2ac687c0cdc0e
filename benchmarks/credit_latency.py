"""How much later a step's sample is learned when the network is slow, and whether any press
loses credit.

The server finishes a step (learns from it) only once the page has reported a participant
time past the step's credit window (``docs/protocol.md``, Timing), so network latency can
only delay learning, never cost credit. For each one-way latency (through a proxy that delays
every packet, ± ``--jitter``), a scripted participant (``kermitbot/harness/latency_client.py``)
trains one run of ``--steps`` steps on one server; its log is replayed to find, for every
step k, the step j whose choice first used k's sample. Printed per latency: the mean of j − (k + 1)
(steps from k's successor to the first step chosen knowing k), how much later than at 0 ms
that is in milliseconds, and how many presses' stored credits equal the rule computed from
the client's own times.

Run: ``python benchmarks/credit_latency.py [--step-ms 800 300] [--latency-ms 0 150 300]``.
"""

from __future__ import annotations

import argparse
import asyncio
import statistics
import sys
import tempfile
from pathlib import Path

# for the tests' scripted participant, proxy and server helpers
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from sqlalchemy import select

from agent.config import LearnerConfig
from agent.engine import RunSpec, StepTaken, StopRule
from agent.gridworld import TaskSpec
from agent.presets import ConditionSpec
from agent.replay import events_from_log, replay_run
from app.live.runs import as_row
from app.main import prepare_database
from app.settings import Settings
from kermitbot.harness.latency_client import ScriptedParticipant, credits_by_the_rule
from kermitbot.harness.live_server import live_server
from kermitbot.harness.tcp_proxy import TcpProxy
from kermitbot.study.experiments import create_experiment
from kermitbot.study.models import Credit, Participant, Press, Run, Step

SHARE_TOLERANCE = 1e-5  # float64 epoch seconds: see tests/app/test_latency.py


def measure(step_ms: int, latencies_ms: list[int], jitter_ms: int, steps: int) -> None:
    with tempfile.TemporaryDirectory() as folder:
        url = f"sqlite:///{Path(folder) / 'latency.db'}"
        db = prepare_database(Settings(database_url=url))
        condition = ConditionSpec(
            "vi-0.99", RunSpec(TaskSpec(), LearnerConfig(gamma=0.99), StopRule(steps, None))
        )
        with db.transaction() as session:
            create_experiment(session, "latency", [condition], name="Latency")
        pause_ms = str(1.25 * step_ms)  # the study's 1 s pause after the water, in proportion
        server = live_server(
            url, step_ms=str(step_ms), episode_end_pause_ms=pause_ms, practice_steps="5"
        )
        with server as base:
            port = int(base.rsplit(":", 1)[1])
            proxies = [
                TcpProxy([port], ms / 1000, min(jitter_ms, ms) / 1000, seed=ms)
                for ms in latencies_ms
            ]
            participants = []
            for ms, proxy in zip(latencies_ms, proxies, strict=True):
                ws_base = f"http://127.0.0.1:{proxy.start()}"
                participants.append(
                    ScriptedParticipant(base, "latency", f"l{ms}", seed=7, ws_base=ws_base)
                )

            async def everyone() -> None:
                await asyncio.gather(
                    *(p.run(timeout_s=steps * step_ms / 100) for p in participants)
                )

            try:
                asyncio.run(everyone())
            finally:
                for proxy in proxies:
                    proxy.stop()
        baseline = None
        print(f"{step_ms} ms steps, {steps} training steps, jitter ±{jitter_ms} ms")
        print("latency ms | steps to learn (mean, max) | later than at 0 ms | credits = rule")
        with db.session() as session:
            for ms, participant in zip(latencies_ms, participants, strict=True):
                person = session.scalar(
                    select(Participant).where(Participant.prolific_pid == participant.name)
                )
                assert person is not None
                run = session.scalar(
                    select(Run).where(Run.participant_id == person.id, Run.phase == "training")
                )
                assert run is not None
                rows = session.scalars(select(Step).where(Step.run_id == run.id)).all()
                presses = session.scalars(select(Press).where(Press.run_id == run.id))
                _, outputs = replay_run(
                    RunSpec.from_dict(run.run_spec),
                    run.seed,
                    events_from_log([as_row(s) for s in rows], [as_row(f) for f in presses]),
                )
                lags = [
                    out.step - (f.step + 1)
                    for out in outputs
                    if isinstance(out, StepTaken)
                    for f in out.finished
                ]
                mean = statistics.fmean(lags)
                baseline = mean if baseline is None else baseline
                log = participant.logs["training"]
                expected = credits_by_the_rule(log)
                stored: dict[int, dict[int, float]] = {}
                for c in session.scalars(select(Credit).where(Credit.run_id == run.id)):
                    stored.setdefault(c.press_seq, {})[c.step_index] = c.share
                equal = sum(
                    all(
                        abs(stored.get(seq, {}).get(k, 0.0) - expected.get((seq, k), 0.0))
                        <= SHARE_TOLERANCE
                        for k in range(steps)
                    )
                    for seq in log.presses
                )
                later = (mean - baseline) * step_ms
                print(
                    f"{ms:10d} | {mean:10.2f}, {max(lags):2d}            | {later:+8.0f} ms "
                    f"     | {equal}/{len(log.presses)}"
                )
        db.dispose()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--step-ms", type=int, nargs="+", default=[800, 300])
    parser.add_argument("--latency-ms", type=int, nargs="+", default=[0, 150, 300])
    parser.add_argument("--jitter-ms", type=int, default=0, help="± uniform, each way")
    parser.add_argument("--steps", type=int, default=100)
    args = parser.parse_args()
    for step_ms in args.step_ms:
        measure(step_ms, args.latency_ms, args.jitter_ms, args.steps)


if __name__ == "__main__":
    main()
