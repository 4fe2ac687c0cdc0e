"""The server's garbage-collection policy (``app.collector``): what it collects, and when."""

from __future__ import annotations

import asyncio
import gc
import weakref
from collections.abc import Iterator

import pytest

from app.collector import NEVER, YOUNG_EVERY_S, CollectorPolicy


class Node:
    """A reference cycle: freed only by the cycle collector."""

    def __init__(self) -> None:
        self.me = self


class FakeClock:
    def __init__(self) -> None:
        self.now = 1000.0

    def __call__(self) -> float:
        return self.now


@pytest.fixture
def policy() -> Iterator[CollectorPolicy]:
    before = gc.get_threshold()
    installed = CollectorPolicy(full_every_s=60.0, clock=FakeClock())
    installed.install()
    gc.disable()  # no automatic collection: what is collected here, the policy collected
    try:
        yield installed
    finally:
        gc.enable()
        installed.uninstall()
        assert gc.get_threshold() == before


def cycle() -> weakref.ref[Node]:
    return weakref.ref(Node())


def test_install_freezes_the_start_up_heap_and_turns_off_cpythons_older_collections(
    policy: CollectorPolicy,
) -> None:
    assert gc.get_freeze_count() > 0
    young, middle, old = gc.get_threshold()
    assert young > 0 and middle == NEVER and old == NEVER
    policy.uninstall()
    assert gc.get_freeze_count() == 0


def test_young_cycles_go_on_the_timer_and_promoted_ones_wait_for_a_full_collection(
    policy: CollectorPolicy,
) -> None:
    alive = Node()
    promoted = weakref.ref(alive)
    gc.collect(0)  # a young collection that finds it alive moves it to the older generation
    del alive  # garbage now, in the older generation
    assert promoted() is not None
    dead_young = cycle()
    assert dead_young() is not None

    async def a_few_ticks() -> None:
        task = asyncio.ensure_future(policy.run(lambda: 1))
        await asyncio.sleep(YOUNG_EVERY_S * 5)
        task.cancel()
        with pytest.raises(asyncio.CancelledError):
            await task

    asyncio.run(a_few_ticks())
    assert dead_young() is None  # collected by the timed young collections
    assert promoted() is not None  # not examined again by them
    assert policy.collect_fully(live_sessions=1) >= 1
    assert promoted() is None
    assert policy.pauses.count[0] >= 2 and policy.pauses.count[2] == 1


def test_a_full_collection_waits_for_the_schedule_while_anyone_is_live(
    policy: CollectorPolicy,
) -> None:
    clock = policy.clock
    assert isinstance(clock, FakeClock)
    assert not policy.full_collection_due(live_sessions=0)  # nobody was ever live: no need
    assert not policy.full_collection_due(live_sessions=3)
    clock.now += 59.0
    assert not policy.full_collection_due(live_sessions=3)
    clock.now += 1.0
    assert policy.full_collection_due(live_sessions=3)  # the schedule
    policy.collect_fully(live_sessions=3)
    assert not policy.full_collection_due(live_sessions=3)
    assert policy.full_collection_due(live_sessions=0)  # the last one left: costs nobody
    policy.collect_fully(live_sessions=0)
    assert not policy.full_collection_due(live_sessions=0)  # and only once


def test_pauses_are_summarised_per_generation(policy: CollectorPolicy) -> None:
    gc.collect(0)
    policy.collect_fully(live_sessions=0)
    text = policy.pauses.summary()
    assert text.startswith("generation 0: 1 (max ") and "full: 1 (max " in text
