"""Credit under network latency: a scripted participant's stored credits equal the rule
computed from its own times alone, whether its socket is direct or goes through a network
that delays every packet 150 ± 60 ms each way; replaying the log gives the same credits."""

from __future__ import annotations

import asyncio

import pytest
from sqlalchemy import select
from sqlalchemy.orm import Session

from agent.config import LearnerConfig
from agent.engine import RunSpec, StopRule
from agent.gridworld import TaskSpec
from agent.presets import ConditionSpec
from app.main import prepare_database
from app.settings import Settings
from kermitbot.harness.latency_client import ClientLog, ScriptedParticipant, credits_by_the_rule
from kermitbot.harness.live_server import live_server
from kermitbot.harness.tcp_proxy import tcp_proxy
from kermitbot.study.experiments import create_experiment
from kermitbot.study.models import Participant, Press, Run, SessionEvent, Step
from tests.app.log_checks import replayed_credits, stored_credits

LATENCY_S, JITTER_S = 0.15, 0.06
SHARE_TOLERANCE = 1e-5


def check_run(session: Session, name: str, phase: str, log: ClientLog) -> None:
    participant = session.scalar(select(Participant).where(Participant.prolific_pid == name))
    assert participant is not None and participant.stage == "survey"
    run = session.scalar(
        select(Run).where(Run.participant_id == participant.id, Run.phase == phase)
    )
    assert run is not None and run.end_reason == "steps"
    assert run.end_participant_time == log.stopped  # the run ended when the page stopped
    shown = session.execute(select(Step.index, Step.shown_time).where(Step.run_id == run.id))
    assert {index: t for index, t in shown} == log.shown
    presses = session.scalars(select(Press).where(Press.run_id == run.id)).all()
    assert {f.seq: (f.participant_time, f.value) for f in presses} == log.presses
    assert all(f.ordinal is not None for f in presses)  # every press reached the learner
    # Times are epoch seconds (float64 steps of 0.24 µs), so two correct computations of a
    # share in different orders differ by up to about 1e-6 of a share (0.25 µs of time).
    expected = {k: v for k, v in credits_by_the_rule(log).items() if v > SHARE_TOLERANCE}
    stored = {k: v for k, v in stored_credits(session, run).items() if v > SHARE_TOLERANCE}
    assert stored.keys() == expected.keys(), (name, phase)
    assert stored == pytest.approx(expected, abs=SHARE_TOLERANCE), (name, phase)
    assert replayed_credits(session, run) == stored_credits(session, run)


@pytest.mark.slow
@pytest.mark.parametrize(("step_ms", "steps"), [(300, 50), (800, 20)])
def test_credits_follow_the_participants_clock_through_a_slow_network(
    database_url: str, step_ms: int, steps: int
) -> None:
    db = prepare_database(Settings(database_url=database_url))
    condition = ConditionSpec(
        "vi-0.99", RunSpec(TaskSpec(), LearnerConfig(gamma=0.99), StopRule(steps, None))
    )
    with db.transaction() as session:
        create_experiment(session, "slow", [condition], name="Latency", completion_code="LATE")
    participants = []
    server = live_server(
        database_url,
        step_ms=str(step_ms),
        episode_end_pause_ms=str(1.25 * step_ms),  # the study's 1 s, in proportion
        practice_steps="6",
    )
    with server as base, tcp_proxy([int(base.rsplit(":", 1)[1])], LATENCY_S, JITTER_S) as proxy:
        slow_base = f"http://127.0.0.1:{proxy.port}"
        participants = [
            ScriptedParticipant(base, "slow", f"direct-{step_ms}", seed=step_ms),
            ScriptedParticipant(base, "slow", f"slow-{step_ms}", seed=step_ms, ws_base=slow_base),
        ]

        async def both() -> None:
            await asyncio.gather(*(p.run() for p in participants))

        asyncio.run(both())
    with db.session() as session:
        for participant in participants:
            assert participant.logs["training"].presses  # the script pressed, also at the end
            for phase in ("practice", "training"):
                check_run(session, participant.name, phase, participant.logs[phase])
        kinds = set(session.scalars(select(SessionEvent.kind)))
        assert not kinds & {"late-press", "stop-unconfirmed", "protocol-error"}, kinds
    db.dispose()
