"""Credit assignment against hand-computed integrals of the delay density."""

from __future__ import annotations

import math

import pytest
from scipy import integrate, stats

from agent.credit import CreditAssigner, GammaDelay, Press, UniformDelay, interval_credit


def assigner_with_steps(times: list[float | None]) -> CreditAssigner:
    credit = CreditAssigner(UniformDelay())
    for k, t in enumerate(times):
        credit.add_step(k, state=k, action=0)
        if t is not None:
            credit.step_shown(k, t)
    return credit


def labels(finished: list) -> dict[int, float]:  # type: ignore[type-arg]
    return {f.step: f.label for f in finished}


def test_press_straddling_two_steps_splits_by_overlap() -> None:
    # window [0.60, 0.85]: 0.20 s in step 0 [0, 0.8), 0.05 s in step 1 [0.8, 1.6)
    credit = assigner_with_steps([0.0, 0.8, 1.6, 2.4])
    credit.add_press(Press(seq=1, value=1.0, time=1.0, step_on_screen=1))
    credit.advance_clock(3.0)
    got = labels(credit.finish_ready())
    assert got == pytest.approx({0: 0.8, 1: 0.2, 2: 0.0})
    assert 3 not in got  # its successor was never shown


def test_credits_of_one_press_sum_to_one_and_are_reported_per_step() -> None:
    credit = assigner_with_steps([0.0, 0.8, 1.6, 2.4])
    credit.add_press(Press(7, -1.0, 1.0, 1))
    credit.advance_clock(3.0)
    finished = credit.finish_ready()
    shares = [share for f in finished for seq, share in f.credits if seq == 7]
    assert sum(shares) == pytest.approx(1.0)
    assert labels(finished)[0] == pytest.approx(-0.8)


def test_paused_step_is_longer_and_takes_the_whole_press() -> None:
    credit = assigner_with_steps([0.0, 0.8, 5.0, 5.8])
    credit.add_press(Press(1, 1.0, 3.0, 1))  # window [2.6, 2.85] inside step 1 [0.8, 5.0)
    credit.add_press(Press(2, 1.0, 5.2, 2))  # window [4.8, 5.05]: 0.2 in step 1, 0.05 in step 2
    credit.advance_clock(10.0)
    got = labels(credit.finish_ready())
    assert got == pytest.approx({0: 0.0, 1: 1.0 + 0.8, 2: 0.2})


def test_press_arriving_before_the_step_it_credits_is_shown() -> None:
    credit = assigner_with_steps([0.0])
    credit.add_step(1, 1, 0)
    credit.add_press(Press(1, 1.0, 1.0, 0))  # credits step 1, whose shown report is late
    assert credit.finish_ready() == []  # step 0 cannot finish: step 1 not yet shown
    credit.step_shown(1, 0.8)
    credit.add_step(2, 2, 0)
    credit.step_shown(2, 1.6)
    credit.advance_clock(2.1)
    assert labels(credit.finish_ready()) == pytest.approx({0: 0.8, 1: 0.2})


def test_presses_out_of_order_give_the_same_labels() -> None:
    in_order = assigner_with_steps([0.0, 0.8, 1.6, 2.4])
    reordered = assigner_with_steps([0.0, 0.8, 1.6, 2.4])
    presses = [Press(1, 1.0, 0.5, 0), Press(2, -1.0, 1.0, 1), Press(3, 1.0, 1.9, 2)]
    for p in presses:
        in_order.add_press(p)
    for p in reversed(presses):
        reordered.add_press(p)
    for c in (in_order, reordered):
        c.advance_clock(3.0)
    a, b = labels(in_order.finish_ready()), labels(reordered.finish_ready())
    assert a == pytest.approx(b)
    # step 0: press1 window [0.10,0.35] → 1.0; press2 window [0.60,0.85] → 0.8 of -1
    assert a[0] == pytest.approx(1.0 - 0.8)
    # step 1: press2 0.2 of -1; press3 window [1.50, 1.75]: 0.1 in step 1, 0.15 in step 2
    assert a[1] == pytest.approx(-0.2 + 0.4)
    assert a[2] == pytest.approx(0.6)


def test_a_step_finishes_only_when_no_press_can_still_credit_it() -> None:
    credit = assigner_with_steps([0.0, 0.8])
    credit.advance_clock(1.19)
    assert credit.finish_ready() == []  # a press at 1.19 s still reaches back to 0.79 s
    credit.advance_clock(1.201)
    assert [f.step for f in credit.finish_ready()] == [0]


def test_late_press_loses_the_share_of_finished_steps() -> None:
    credit = assigner_with_steps([0.0, 0.8, 1.6])
    credit.advance_clock(1.5)
    assert [f.step for f in credit.finish_ready()] == [0]
    credit.add_press(Press(1, 1.0, 1.0, 1))  # 0.8 of it belonged to the finished step 0
    got = labels(credit.finish_all(end_time=2.4))
    assert got == pytest.approx({1: 0.2, 2: 0.0})


def test_end_of_run_closes_the_last_step_at_the_end_time() -> None:
    credit = assigner_with_steps([0.0, 0.8])
    credit.add_press(Press(1, 1.0, 1.7, 1))  # window [1.30, 1.55] inside [0.8, 1.6)
    credit.add_press(Press(2, 1.0, 1.9, 1))  # window [1.50, 1.75]: 0.1 inside
    got = labels(credit.finish_all(end_time=1.6))
    assert got == pytest.approx({0: 0.0, 1: 1.0 + 0.4})
    assert credit.steps == []


def test_step_never_shown_gets_no_credit_but_is_still_a_sample() -> None:
    credit = assigner_with_steps([0.0, None, 1.6, 2.4])
    credit.add_press(Press(1, 1.0, 1.0, 1))  # window [0.60, 0.85]: all in step 0 [0, 1.6)
    credit.advance_clock(3.0)
    assert labels(credit.finish_ready()) == pytest.approx({0: 1.0, 1: 0.0, 2: 0.0})


def test_gamma_delay_credit_matches_numerical_integral_of_the_density() -> None:
    delay = GammaDelay(shape=2.0, scale=0.28, truncate_at=1.2)
    density = stats.gamma(a=2.0, scale=0.28)
    mass, _ = integrate.quad(density.pdf, 0.0, 1.2)
    press, start, end = 1.3, 0.4, 1.2  # delays in (0.1, 0.9]
    expected, _ = integrate.quad(density.pdf, press - end, press - start)
    assert interval_credit(delay, press, start, end) == pytest.approx(expected / mass, rel=1e-9)

    # closed form of the Erlang-2 CDF, as a second reference
    def erlang2(x: float) -> float:
        return 1 - math.exp(-x / 0.28) * (1 + x / 0.28)

    closed = (erlang2(0.9) - erlang2(0.1)) / erlang2(1.2)
    assert interval_credit(delay, press, start, end) == pytest.approx(closed, rel=1e-12)


def test_uniform_credit_is_overlap_over_window() -> None:
    delay = UniformDelay()
    assert interval_credit(delay, 1.0, 0.0, 0.8) == pytest.approx(0.2 / 0.25)
    assert interval_credit(delay, 1.0, 0.8, 1.6) == pytest.approx(0.05 / 0.25)
    assert interval_credit(delay, 1.0, 1.6, 2.4) == 0.0


def test_serialisation_round_trip_keeps_pending_state() -> None:
    credit = assigner_with_steps([0.0, 0.8])
    credit.add_step(2, 2, 1)
    credit.add_press(Press(1, 1.0, 1.0, 1))
    copy = CreditAssigner.from_dict(credit.to_dict())
    assert copy.to_dict() == credit.to_dict()
    copy.step_shown(2, 1.6)
    credit.step_shown(2, 1.6)
    assert labels(copy.finish_all(2.4)) == labels(credit.finish_all(2.4))


def test_unknown_step_shown_is_refused() -> None:
    credit = assigner_with_steps([0.0])
    with pytest.raises(ValueError):
        credit.step_shown(5, 1.0)
