"""Whether the database is taking this process's writes, and when it was not: for the log
and the admin pages (an experimenter must learn that the disk filled up or the database
restarted, and that the study went on once it came back)."""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

from sqlalchemy.exc import DBAPIError, InterfaceError, OperationalError

log = logging.getLogger(__name__)

REASON_CHARS = 240
QUIET_S = 2.0
"""An outage ends at the first write that succeeds this long after the last failure: on a
full disk small writes may succeed between failing ones, and one success is not a recovery."""


@dataclass
class Outage:
    """A time during which writes failed: from the first failure to the first success after."""

    began: float
    """Unix time of the first failed write."""
    reason: str
    """The database's own words for the latest failure."""
    last_failure: float
    failures: int = 1
    ended: float | None = None

    @property
    def seconds(self) -> float | None:
        return None if self.ended is None else self.ended - self.began


def database_away(error: BaseException) -> bool:
    """The database could not take a write at all (unreachable, restarting, its disk full,
    a lock held too long), as opposed to refusing one row (a constraint, a value it cannot
    store): only the first is an outage, and only then is the page told to wait."""
    if isinstance(error, OperationalError | InterfaceError):
        return True
    return isinstance(error, DBAPIError) and error.connection_invalidated


def reason_of(error: BaseException) -> str:
    """The driver's message (``database or disk is full``, ``terminating connection due to
    administrator command``…), one line, without SQLAlchemy's wrapping."""
    cause = getattr(error, "orig", None) or error
    text = " ".join(str(cause).split()) or type(cause).__name__
    return text[:REASON_CHARS]


class WriteHealth:
    """Failures and recoveries of the writes of one process, the last ``keep`` outages."""

    def __init__(self, keep: int = 10, clock: Callable[[], float] = time.time) -> None:
        self.outages: deque[Outage] = deque(maxlen=keep)
        self.clock = clock
        self._lock = threading.Lock()  # the recorder's lanes commit on threads of their own

    @property
    def current(self) -> Outage | None:
        """The outage going on now, if writes are failing."""
        last = self.outages[-1] if self.outages else None
        return last if last is not None and last.ended is None else None

    def failed(self, error: BaseException) -> None:
        reason = reason_of(error)
        with self._lock:
            self._failed(reason)

    def _failed(self, reason: str) -> None:
        outage = self.current
        now = self.clock()
        if outage is None:
            self.outages.append(Outage(now, reason, now))
            log.error(
                "database writes are failing (%s); participants see 'Saving…', and what they "
                "send is kept until the database takes it",
                reason,
            )
            return
        outage.failures += 1
        outage.reason = reason
        outage.last_failure = now

    def succeeded(self) -> None:
        if self.current is None:  # the common case, without taking the lock
            return
        with self._lock:
            outage, now = self.current, self.clock()
            if outage is not None and now - outage.last_failure >= QUIET_S:
                self._ended(outage, now)

    def _ended(self, outage: Outage, now: float) -> None:
        outage.ended = now
        log.warning(
            "database writes resumed after %.1f s (%d failed writes, each retried or sent "
            "again by its page); last failure: %s",
            outage.ended - outage.began,
            outage.failures,
            outage.reason,
        )
