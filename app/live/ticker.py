"""One event-loop timer for every live session's timed work.

At 1,000 participants the server takes 1,250 steps a second, and each step is two timed
moments (chosen and committed a little before it is due, sent when due) plus a deadline for
acknowledging "shown" reports. As one coroutine per session with ``asyncio.sleep`` for each,
every moment cost a coroutine resumption, a future, a timer handle and a libuv timer (about a
third of the young objects the collector had to trace). Here each moment is one tuple in a
heap, and one timer wakes the loop for everything due, which runs as plain callbacks in due
order (sends first when the loop is behind), in a batch: steps chosen in one tick go to the
database in one group commit.

Callbacks must not block or await; the little work that must (a phase change) they hand to a
task. A callback that raises is logged and does not stop the others.

Each tick costs a wake-up of the event loop, and on a virtual machine going idle and waking
again costs far more than the work of a tick (``docs/benchmarks.md``, *The floor of a live step*).
A tick on time runs everything due within ``TICK_SLACK_S`` (5 ms), so one wake-up serves every
session with a moment in those 5 ms: a step may be sent up to 5 ms early, less than the 16.7 ms
frame the page waits for to draw it, and credit follows the frame's time, not the send's. A
late tick (the loop was busy) runs only what is due.
"""

from __future__ import annotations

import asyncio
import heapq
import itertools
import logging
import time
from collections.abc import Callable, Coroutine
from typing import Any

log = logging.getLogger(__name__)

Callback = Callable[[Any], None]

TICK_SLACK_S = 0.005
"""An entry due within this much of now runs in the current tick (``docs/benchmarks.md``
measures the server's CPU a step against 1 ms)."""


class Ticker:
    """Two heaps of ``(due, order, callback, argument)`` on ``time.monotonic()``'s clock,
    served by one ``call_later`` timer armed for the earliest entry.

    Entries are urgent (a step's send: lateness there is what the participant sees) or not
    (choosing the next step, which has ``step_lead_ms`` of slack before its send is due).
    When the loop falls behind, every urgent entry that is due runs before any other that is
    due, so a burst of late work delays the choices, not the sends.

    ``slack_s``: an entry due within this much of now runs in the current tick."""

    def __init__(self, slack_s: float = TICK_SLACK_S) -> None:
        self.slack_s = slack_s
        self._urgent: list[tuple[float, int, Callback, Any]] = []
        self._relaxed: list[tuple[float, int, Callback, Any]] = []
        self._order = itertools.count()  # ties run in the order scheduled
        self._timer: asyncio.TimerHandle | None = None
        self._armed_for = float("inf")
        self._closed = False
        self.ticks = 0

    def __len__(self) -> int:
        return len(self._urgent) + len(self._relaxed)

    def call_at(
        self, due: float, callback: Callback, argument: Any = None, *, urgent: bool = False
    ) -> None:
        """Run ``callback(argument)`` at ``due`` (monotonic seconds) or as soon after as the
        loop allows. Entries cannot be cancelled: a callback checks that it is still wanted."""
        if self._closed:
            return
        heap = self._urgent if urgent else self._relaxed
        heapq.heappush(heap, (due, next(self._order), callback, argument))
        if due < self._armed_for - self.slack_s:
            self._arm(due)

    def _arm(self, due: float) -> None:
        if self._timer is not None:
            self._timer.cancel()
        self._armed_for = due
        self._timer = asyncio.get_running_loop().call_later(
            max(0.0, due - time.monotonic()), self._tick
        )

    def _tick(self) -> None:
        armed_for = self._armed_for
        self._timer, self._armed_for = None, float("inf")
        self.ticks += 1
        urgent, relaxed = self._urgent, self._relaxed
        now = time.monotonic()
        # Running what is due within the slack saves a wake-up only if the loop would go idle
        # meanwhile. A tick that comes more than the slack late finds the loop busy: there is
        # no wake-up to save, and work run before its time would hold up the messages waiting
        # behind it (participants arriving, presses). The horizon is fixed for the tick: a
        # callback that plans its next moment within the slack (a busy session trying again
        # half a short step later) must not hold the loop.
        horizon = now if now - armed_for > self.slack_s else now + self.slack_s
        while True:
            if urgent and urgent[0][0] <= horizon:
                _, _, callback, argument = heapq.heappop(urgent)
            elif relaxed and relaxed[0][0] <= horizon:
                _, _, callback, argument = heapq.heappop(relaxed)
            else:
                break
            try:
                callback(argument)
            except Exception:
                log.exception("timed callback %r failed", callback)
        if not self._closed and (urgent or relaxed):
            self._arm(min(heap[0][0] for heap in (urgent, relaxed) if heap))

    def close(self) -> None:
        """Drop everything scheduled; later ``call_at``s do nothing."""
        self._closed = True
        if self._timer is not None:
            self._timer.cancel()
            self._timer = None
        self._urgent.clear()
        self._relaxed.clear()


def start_eagerly(coroutine: Coroutine[Any, Any, None]) -> asyncio.Task[None] | None:
    """Run ``coroutine`` now, up to its first suspension: None if it finished (an open
    socket's send does, having nothing to wait for), else a task that runs the rest.

    A timed callback cannot await, and a task per message would bring back the cost the
    ticker removes; but a socket whose peer stops reading must hold up only its own
    messages, so the rare send that has to wait goes on in a task of its own. Raises what
    the coroutine raises before suspending."""
    try:
        waiting_on = coroutine.send(None)
    except StopIteration:
        return None
    return asyncio.ensure_future(_resume(coroutine, waiting_on))


async def _resume(coroutine: Coroutine[Any, Any, None], waiting_on: Any) -> None:
    """What a task does for a coroutine that suspended: resume it whenever the future it
    waits on is done (it reads that future's result itself), pass a cancellation in."""
    while True:
        try:
            if isinstance(waiting_on, asyncio.Future):
                await asyncio.wait((waiting_on,))
            else:  # a bare yield: let the loop run once
                await asyncio.sleep(0)
        except asyncio.CancelledError as cancelled:
            if isinstance(waiting_on, asyncio.Future):
                waiting_on.cancel()
            try:
                waiting_on = coroutine.throw(cancelled)
            except StopIteration:
                return
            continue
        try:
            waiting_on = coroutine.send(None)
        except StopIteration:
            return
