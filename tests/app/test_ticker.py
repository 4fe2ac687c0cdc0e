"""The ticker (one timer for every session's timed moments) and eager starts of sends."""

from __future__ import annotations

import asyncio
import time
from collections.abc import Coroutine
from typing import Any

import pytest

from app.live import ticker as ticker_module
from app.live.ticker import Ticker, start_eagerly


def run(coroutine: Coroutine[Any, Any, None]) -> None:
    asyncio.run(coroutine)


def test_callbacks_run_in_due_order_not_before_they_are_due() -> None:
    ran: list[tuple[str, float]] = []

    async def main() -> None:
        ticker = Ticker()
        now = time.monotonic()
        for name, delay in [("c", 0.06), ("a", 0.02), ("b", 0.04), ("a2", 0.02)]:
            ticker.call_at(now + delay, lambda arg: ran.append((arg, time.monotonic())), name)
        await asyncio.sleep(0.12)
        assert len(ticker) == 0
        due = {"a": now + 0.02, "a2": now + 0.02, "b": now + 0.04, "c": now + 0.06}
        for name, at in ran:
            assert at >= due[name] - ticker.slack_s

    run(main())
    assert [name for name, _ in ran] == ["a", "a2", "b", "c"]  # ties in the order scheduled


def test_when_the_loop_is_behind_urgent_entries_run_before_other_due_ones() -> None:
    order: list[str] = []

    async def main() -> None:
        ticker = Ticker()
        now = time.monotonic()
        ticker.call_at(now + 0.01, order.append, "choose")
        ticker.call_at(now + 0.02, order.append, "send", urgent=True)
        ticker.call_at(now + 0.03, order.append, "choose later")
        ticker.call_at(now + 0.5, order.append, "not yet", urgent=True)
        time.sleep(0.05)  # the loop is held up: all but the last are overdue when it is back
        await asyncio.sleep(0.1)
        ticker.close()

    run(main())
    assert order == ["send", "choose", "choose later"]


def test_an_earlier_entry_rearms_the_timer() -> None:
    ran: list[float] = []

    async def main() -> None:
        ticker = Ticker()
        now = time.monotonic()
        ticker.call_at(now + 0.5, lambda _: ran.append(time.monotonic() - now))
        ticker.call_at(now + 0.02, lambda _: ran.append(time.monotonic() - now))
        await asyncio.sleep(0.2)
        ticker.close()

    run(main())
    assert len(ran) == 1 and ran[0] < 0.2  # the early one ran early; the late one never


def test_a_failing_callback_is_logged_and_the_rest_run(caplog: pytest.LogCaptureFixture) -> None:
    ran: list[int] = []

    def fail(_: object) -> None:
        raise RuntimeError("boom")

    async def main() -> None:
        ticker = Ticker()
        now = time.monotonic()
        ticker.call_at(now, fail)
        ticker.call_at(now, ran.append, 1)
        ticker.call_at(now + 0.01, ran.append, 2)
        await asyncio.sleep(0.05)

    run(main())
    assert ran == [1, 2]
    assert "boom" in caplog.text


class SetClock:
    """``time.monotonic`` as the ticker reads it, set by the test (the event loop's timers
    keep the real clock), so that a tick's lateness does not depend on the machine's load."""

    def __init__(self, now: float) -> None:
        self.now = now

    def monotonic(self) -> float:
        return self.now


@pytest.mark.parametrize("late_s", [0.0, 0.040])
def test_a_tick_runs_entries_due_within_the_slack_only_if_it_is_on_time(
    monkeypatch: pytest.MonkeyPatch, late_s: float
) -> None:
    clock = SetClock(100.0)
    monkeypatch.setattr(ticker_module, "time", clock)
    ticks: dict[str, int] = {}

    async def main() -> None:
        ticker = Ticker()
        both_ran = asyncio.Event()

        def note(name: str) -> None:
            ticks[name] = ticker.ticks
            if len(ticks) == 2:
                both_ran.set()

        first_due = 100.010
        ticker.call_at(first_due, note, "first")
        # due just after the tick for "first" runs, within the slack
        ticker.call_at(first_due + late_s + 0.4 * ticker.slack_s, note, "next")
        clock.now = first_due + late_s  # the tick finds the loop this late
        await asyncio.wait_for(both_ran.wait(), timeout=10)

    run(main())
    if late_s == 0.0:  # on time: one wake-up for both
        assert ticks["first"] == ticks["next"]
    else:  # late, the loop busy: nothing run before it is due
        assert ticks["first"] < ticks["next"]


def test_a_callback_that_plans_itself_within_the_slack_does_not_hold_the_loop() -> None:
    ticks: list[int] = []

    async def main() -> None:
        ticker = Ticker()

        def again(_: object) -> None:  # as a busy session choosing again soon
            ticks.append(ticker.ticks)
            if len(ticks) < 200_000:  # a bound, so that a ticker that never yields fails
                ticker.call_at(time.monotonic() + ticker.slack_s / 2, again)

        ticker.call_at(time.monotonic(), again)
        await asyncio.sleep(0.05)  # the loop runs other work meanwhile
        ticker.close()

    run(main())
    assert len(set(ticks)) > 1  # the callbacks were spread over several ticks


def test_entries_made_by_callbacks_that_are_already_due_run_in_the_same_tick() -> None:
    ticks: list[int] = []

    async def main() -> None:
        ticker = Ticker()

        def first(_: object) -> None:
            ticker.call_at(time.monotonic() - 1.0, lambda _: ticks.append(ticker.ticks))
            ticks.append(ticker.ticks)

        ticker.call_at(time.monotonic() + 0.01, first)
        await asyncio.sleep(0.05)

    run(main())
    assert len(ticks) == 2 and ticks[0] == ticks[1]


def test_closing_drops_what_is_scheduled() -> None:
    ran: list[int] = []

    async def main() -> None:
        ticker = Ticker()
        ticker.call_at(time.monotonic() + 0.01, ran.append, 1)
        ticker.close()
        ticker.call_at(time.monotonic(), ran.append, 2)
        await asyncio.sleep(0.05)
        assert len(ticker) == 0

    run(main())
    assert ran == []


def test_a_coroutine_that_need_not_wait_finishes_at_once() -> None:
    done: list[str] = []

    async def send() -> None:  # as a send on a socket that takes it at once: no await
        done.append("sent")

    async def main() -> None:
        assert start_eagerly(send()) is None
        assert done == ["sent"]  # before the event loop ran anything else

    run(main())


def test_a_coroutine_that_must_wait_goes_on_in_a_task_in_order() -> None:
    order: list[str] = []

    async def main() -> None:
        writable = asyncio.Event()

        async def send(text: str) -> None:
            order.append(f"start {text}")
            await writable.wait()
            order.append(f"end {text}")

        rest = start_eagerly(send("a"))
        assert rest is not None and order == ["start a"]
        writable.set()
        await rest
        assert order == ["start a", "end a"]

    run(main())


def test_cancelling_the_rest_cancels_the_coroutine_where_it_waits() -> None:
    seen: list[str] = []

    async def main() -> None:
        never = asyncio.Event()

        async def send() -> None:
            try:
                await never.wait()
            except asyncio.CancelledError:
                seen.append("cancelled inside")
                raise

        rest = start_eagerly(send())
        assert rest is not None
        await asyncio.sleep(0.01)
        rest.cancel()
        with pytest.raises(asyncio.CancelledError):
            await rest

    run(main())
    assert seen == ["cancelled inside"]


def test_errors_come_out_where_they_happen() -> None:
    async def fails_at_once() -> None:
        raise ConnectionError("closed")

    async def fails_later(go: asyncio.Event) -> None:
        await go.wait()
        raise ConnectionError("closed later")

    async def main() -> None:
        with pytest.raises(ConnectionError, match="closed"):
            start_eagerly(fails_at_once())
        go = asyncio.Event()
        rest = start_eagerly(fails_later(go))
        assert rest is not None
        go.set()
        with pytest.raises(ConnectionError, match="closed later"):
            await rest

    run(main())
