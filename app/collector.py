"""The server process's garbage-collection policy: small young collections on a timer, full
collections only when they cost the participants nothing, or on a schedule.

Why: a collection holds the interpreter, so every step due meanwhile is sent late, and its
cost grows with the objects it examines. Every live session holds a few hundred container
objects (its socket's protocol objects, coroutines, the learner's containers), so with many
live participants a full collection pauses every session for a noticeable part of a step.
CPython's own schedule makes full collections often under this load (objects promoted to the
oldest generation reach a quarter of its size quickly, since each step keeps a few objects
alive for most of a step period), and its young collections grow large (it starts one when
allocations outnumber deallocations by 700, and each step frees the last step's objects as it
allocates its own). Objects freed by their reference count (almost all: a step leaves no
reference cycles behind) are freed at once whatever the policy; only cyclic garbage that
outlives one young collection waits for a full one (a few objects per HTTP connection).
The figures are in the README's *Benchmarks*.

So, in a server process:
- the heap alive after start-up (modules, compiled kernels, caches) is frozen out of the
  collector's sight (``gc.freeze``);
- the youngest generation is collected every ``YOUNG_EVERY_S`` (and by CPython's own
  threshold): each examines only what was allocated since and is still alive (fewer objects
  live long enough to be examined at 50 ms than at 20 ms);
- nothing promoted out of it is examined again until a full collection, which runs when no
  participant is live (at the first check after the last one leaves) and otherwise every
  ``full_every_s`` seconds (the settings' ``gc_full_every_s``), so that a busy server's cyclic
  garbage stays bounded;
- every collection's pause is timed, for the operator's log.
"""

from __future__ import annotations

import asyncio
import gc
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

log = logging.getLogger(__name__)

NEVER = 1_000_000_000
"""A threshold for generations 1 and 2 that CPython's own schedule never reaches."""
YOUNG_EVERY_S = 0.05
CHECK_EVERY_S = 5.0


@dataclass
class Pauses:
    """Collections made and the longest and total pause, per generation."""

    count: list[int] = field(default_factory=lambda: [0, 0, 0])
    total_ms: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    max_ms: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])

    def add(self, generation: int, ms: float) -> None:
        self.count[generation] += 1
        self.total_ms[generation] += ms
        self.max_ms[generation] = max(self.max_ms[generation], ms)

    def summary(self) -> str:
        names = ("generation 0", "generation 1", "full")
        return "; ".join(
            f"{name}: {n} (max {top:.1f} ms, total {total:.0f} ms)"
            for name, n, top, total in zip(
                names, self.count, self.max_ms, self.total_ms, strict=True
            )
        )


class CollectorPolicy:
    """Installed by a server process for its lifetime (not by tests that make many apps):
    ``install``, then ``run`` as a task on the server's event loop, ``uninstall`` at the end."""

    def __init__(self, full_every_s: float, clock: Callable[[], float] = time.monotonic) -> None:
        self.full_every_s = full_every_s
        self.clock = clock
        self.pauses = Pauses()
        self.last_full = clock()
        self.busy_since_full = False
        """Whether any participant was live since the last full collection."""
        self._started = 0.0
        self._thresholds: tuple[int, int, int] | None = None

    def _time(self, phase: str, info: dict[str, Any]) -> None:
        if phase == "start":
            self._started = time.perf_counter()
        else:
            self.pauses.add(info["generation"], (time.perf_counter() - self._started) * 1000)

    def install(self) -> None:
        gc.collect()
        gc.freeze()
        self._thresholds = gc.get_threshold()
        young, _, _ = self._thresholds
        gc.set_threshold(young, NEVER, NEVER)
        gc.callbacks.append(self._time)

    def uninstall(self) -> None:
        if self._time in gc.callbacks:
            gc.callbacks.remove(self._time)
        if self._thresholds is not None:
            gc.set_threshold(*self._thresholds)
            self._thresholds = None
        gc.unfreeze()

    def full_collection_due(self, live_sessions: int) -> bool:
        """Now, when nobody would wait for it (and somebody was live since the last one), or
        when the schedule says so."""
        self.busy_since_full = self.busy_since_full or live_sessions > 0
        idle = live_sessions == 0 and self.busy_since_full
        return idle or self.clock() - self.last_full >= self.full_every_s

    def collect_fully(self, live_sessions: int) -> int:
        began = time.perf_counter()
        found = gc.collect()
        self.last_full = self.clock()
        self.busy_since_full = live_sessions > 0
        log.info(
            "full garbage collection with %d live sessions: %.1f ms, %d unreachable objects",
            live_sessions,
            (time.perf_counter() - began) * 1000,
            found,
        )
        return found

    async def run(self, live_sessions: Callable[[], int]) -> None:
        next_check = self.clock() + CHECK_EVERY_S
        while True:
            await asyncio.sleep(YOUNG_EVERY_S)
            gc.collect(0)
            if self.clock() >= next_check:
                next_check = self.clock() + CHECK_EVERY_S
                live = live_sessions()
                if self.full_collection_due(live):
                    self.collect_fully(live)
