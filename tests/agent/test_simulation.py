from __future__ import annotations

import numpy as np

from agent.events import Press, RunEnded, Shown, StepDue
from agent.presets import get_preset
from agent.replay import replay_run
from agent.simulation import simulate_session
from agent.timing import seconds_to_next_step
from agent.trainers import get_population


def run(seed: int, preset: str = "continuing-task", condition: int = 3):  # type: ignore[no-untyped-def]
    spec = get_preset(preset).conditions[condition].run
    rng = np.random.default_rng(seed)
    profile = get_population("crowd").draw(rng)
    return simulate_session(spec, seed, profile, rng, start_time=1000.0)


def test_same_seed_same_session_and_different_seed_differs() -> None:
    a, b, c = run(1), run(1), run(2)
    assert a.events == b.events and a.steps == b.steps
    assert a.events != c.events


def test_a_simulated_session_replays_to_itself() -> None:
    for preset, condition in (("continuing-task", 3), ("local-bias", 1), ("failure-state", 3)):
        session = run(4, preset, condition)
        engine, outputs = replay_run(session.engine.spec, session.engine.seed, session.events)
        assert engine.learner.model.to_dict() == session.engine.learner.model.to_dict()
        np.testing.assert_array_equal(
            engine.learner.state_values(), session.engine.learner.state_values()
        )
        assert [o for o in outputs if o is not outputs[-1]] == session.steps
        assert (engine.goals, engine.steps) == (session.engine.goals, session.engine.steps)


def test_events_come_in_a_live_servers_order() -> None:
    session = run(5)
    assert isinstance(session.events[-1], RunEnded)
    last_time = -1.0
    interval = 0.8  # how long the step on screen stays there (longer after the water)
    shown: dict[int, float] = {}
    steps = iter(session.steps)
    for event in session.events:
        if isinstance(event, StepDue):
            assert event.now is not None and event.now >= last_time
            last_time = event.now
            step = next(steps)
            interval = seconds_to_next_step(step.goal or step.pit)
        elif isinstance(event, Shown):
            shown[event.step] = event.time
            assert 0.004 <= event.time - last_time <= 0.030
        elif isinstance(event, Press):
            # delivered before the next step is due, naming the step on screen at the time
            assert event.time < last_time + interval + 1e-9
            assert shown[event.step_on_screen] <= event.time
            later = shown.get(event.step_on_screen + 1)
            assert later is None or event.time < later


def test_stop_rule_ends_the_session() -> None:
    session = run(6, "episodic-discount", 0)
    assert session.finished is not None
    assert session.engine.steps == 300 or session.engine.goals == 5


def test_a_participant_who_leaves_pauses_the_run() -> None:
    from agent.events import Paused, Resumed
    from agent.simulation import Leave

    spec = get_preset("continuing-task").conditions[3].run
    rng = np.random.default_rng(8)
    profile = get_population("crowd").draw(rng)
    leave = Leave(step=20, after=0.3, away=12.0)
    session = simulate_session(spec, 8, profile, rng, start_time=1000.0, leaves=[leave])
    kinds = [type(e) for e in session.events]
    assert kinds.count(Paused) == 1 and kinds.count(Resumed) == 1
    at = kinds.index(Paused)
    paused, resumed = session.events[at], session.events[at + 1]
    assert isinstance(paused, Paused) and isinstance(resumed, Resumed)
    shown_20 = next(e.time for e in session.events if isinstance(e, Shown) and e.step == 20)
    assert paused.time == shown_20 + 0.3 and resumed.time == paused.time + 12.0
    # the step on screen gets its interval afresh: the next step is due one interval later
    due = [e.now for e in session.events if isinstance(e, StepDue)]
    interval = seconds_to_next_step(session.steps[20].goal or session.steps[20].pit)
    assert resumed.time is not None and due[21] == resumed.time + interval
    # a hidden page takes no keys; presses on either side of the absence are kept
    presses = [e.time for e in session.events if isinstance(e, Press)]
    assert not [t for t in presses if paused.time <= t < resumed.time]
    # the replay sees the same timeline and ends where the simulation did
    engine, outputs = replay_run(spec, 8, session.events)
    assert [o for o in outputs if o is not outputs[-1]] == session.steps
    assert engine.learner.model.to_dict() == session.engine.learner.model.to_dict()


def test_no_step_is_taken_while_the_run_is_paused() -> None:
    import pytest

    from agent.engine import LearnerEngine
    from agent.events import Paused, Resumed

    engine = LearnerEngine(get_preset("continuing-task").conditions[3].run, 1)
    engine.apply(StepDue(0.0))
    engine.apply(Paused(0.5))
    with pytest.raises(RuntimeError, match="paused"):
        engine.apply(StepDue(1.0))
    engine.apply(Resumed(5.0))
    assert engine.apply(StepDue(5.8)) is not None and engine.steps == 2
