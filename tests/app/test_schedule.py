"""The step schedule as a state machine, on a fake clock: no asyncio, no server."""

from __future__ import annotations

import pytest

from app.live.schedule import Choice, Do, Moment, ScheduleState, StepSchedule

STEP, LEAD, WAIT = 0.8, 0.06, 5.0
WATER = 2.6  # the interval after a move into the water (agent.timing, at 0.8 s steps)


def schedule() -> StepSchedule:
    return StepSchedule(STEP, LEAD, WAIT)


def at(moment: Moment | None, do: Do, time: float, generation: int = 1) -> bool:
    return (
        moment is not None
        and moment.do is do
        and moment.at == pytest.approx(time)
        and moment.generation == generation
    )


def state(s: StepSchedule) -> ScheduleState:
    return s.state


def choose(s: StepSchedule, now: float, **facts: object) -> Choice:
    values: dict[str, object] = {
        "paused": False,
        "pauses": 0,
        "busy": False,
        "run_over": False,
        "interval": STEP,
    }
    values.update(facts)
    return s.choose(now, s.generation, **values)  # type: ignore[arg-type]


def test_steps_are_chosen_a_lead_before_they_are_due_and_sent_when_due() -> None:
    s = schedule()
    first = s.start(now=10.0, pauses=0)
    assert first == Moment(Do.CHOOSE, 10.0 - LEAD, 1) and s.state is ScheduleState.STEPPING
    assert choose(s, 9.94) is Choice.TAKE
    assert s.next_moment == Moment(Do.SEND, 10.0, 1)
    after = s.sent(now=10.0, pauses=0, interval=STEP, last=False)
    assert after == Moment(Do.CHOOSE, 10.8 - LEAD, 1)
    # sent 5 ms late: the schedule keeps its own time (no drift)
    assert choose(s, 10.74) is Choice.TAKE
    assert at(
        s.sent(now=10.805, pauses=0, interval=WATER, last=False), Do.CHOOSE, 10.8 + WATER - LEAD
    )


def test_a_schedule_a_whole_step_behind_starts_again_from_now_without_a_burst() -> None:
    s = schedule()
    s.start(now=0.0, pauses=0)
    choose(s, 0.0)
    moment = s.sent(now=2.0, pauses=0, interval=STEP, last=False)  # 1.2 s behind
    assert moment.at == pytest.approx(2.0 - LEAD) and s.next_due == 2.0


def test_a_choice_while_paused_waits_and_the_step_on_screen_gets_a_fresh_interval() -> None:
    s = schedule()
    s.start(now=0.0, pauses=1)
    choose(s, 0.0, pauses=1)
    s.sent(now=0.0, pauses=1, interval=STEP, last=False)
    assert choose(s, 0.74, paused=True, pauses=2) is Choice.WAIT
    assert s.state is ScheduleState.WAITING and s.next_moment is None
    assert at(s.resumed(now=30.0, pauses=2, interval=WATER), Do.CHOOSE, 30.0 + WATER - LEAD)
    assert s.resumed(now=31.0, pauses=2, interval=STEP) is None  # not waiting any more


def test_a_pause_since_the_last_send_restarts_the_interval_even_if_over() -> None:
    s = schedule()
    s.start(now=0.0, pauses=0)
    choose(s, 0.0)
    s.sent(now=0.0, pauses=0, interval=STEP, last=False)
    assert choose(s, 0.74, pauses=2) is Choice.LATER  # hidden and shown again meanwhile
    assert at(s.next_moment, Do.CHOOSE, 0.74 + STEP - LEAD)
    assert choose(s, 0.74 + STEP - LEAD, pauses=2) is Choice.TAKE


def test_a_busy_page_or_planner_puts_the_choice_off_by_a_step() -> None:
    s = schedule()
    s.start(now=0.0, pauses=0)
    assert choose(s, 0.0, busy=True) is Choice.LATER
    assert at(s.next_moment, Do.CHOOSE, STEP - LEAD)


def test_after_the_last_steps_interval_the_page_is_asked_to_stop_then_given_up_on() -> None:
    s = schedule()
    s.start(now=0.0, pauses=0)
    choose(s, 0.0)
    end = s.sent(now=0.0, pauses=0, interval=STEP, last=True)
    assert end == Moment(Do.END, STEP, 1)
    assert s.end(now=0.8, generation=1) and s.state is ScheduleState.STOPPING
    assert s.next_moment == Moment(Do.GIVE_UP_WAITING, 0.8 + WAIT, 1)
    assert not s.end(now=0.9, generation=1)  # asked once
    assert s.give_up_waiting(1) and state(s) is ScheduleState.ENDING
    assert not s.stopped(run_over=True)  # an answer after giving up changes nothing
    s.ended()
    assert state(s) is ScheduleState.IDLE


def test_the_pages_answer_ends_the_run_once_and_disowns_the_deadline() -> None:
    s = schedule()
    s.start(now=0.0, pauses=0)
    choose(s, 0.0)
    s.sent(now=0.0, pauses=0, interval=STEP, last=True)
    s.end(now=0.8, generation=1)
    assert s.stopped(run_over=True) and state(s) is ScheduleState.ENDING
    assert not s.stopped(run_over=True)  # a repeat
    assert not s.give_up_waiting(1)  # the deadline's moment is stale


def test_a_resumed_run_whose_last_step_was_taken_goes_straight_to_its_end() -> None:
    s = schedule()
    s.start(now=0.0, pauses=0)
    assert choose(s, 0.0, run_over=True) is Choice.END
    assert s.state is ScheduleState.STOPPING
    assert s.next_moment == Moment(Do.GIVE_UP_WAITING, WAIT, 1)


def test_an_answer_resent_to_a_new_server_process_is_taken_before_stepping() -> None:
    s = schedule()
    assert not s.stopped(run_over=False)  # the run has steps to go: refused
    assert s.stopped(run_over=True) and s.state is ScheduleState.ENDING


def test_moments_of_a_stopped_schedule_are_stale() -> None:
    s = schedule()
    s.start(now=0.0, pauses=0)
    s.stop()
    assert s.state is ScheduleState.IDLE
    assert s.choose(0.0, 1, paused=False, pauses=0, busy=False, run_over=False, interval=STEP) is (
        Choice.STALE
    )
    assert not s.end(now=0.0, generation=1)
    s.start(now=1.0, pauses=0)
    assert s.generation == 3 and not s.current(1)
