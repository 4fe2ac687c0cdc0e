"""Limits counted in the database, so that every server process sharing it counts together:
``allow`` counts one event under a key and says whether it is within the limit of the
current fixed window (a window of ``window_s`` seconds starting at a multiple of it). A key
keeps one row, its current window's, so the table holds one row per address and experiment
(and per address and login name) ever counted."""

from __future__ import annotations

import hashlib
import math

from sqlalchemy import insert, update
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from kermitbot.study.models import Throttle


def throttle_key(scope: str, *parts: str) -> str:
    """A key that names ``scope`` and hides what it counts (an address, a user name)."""
    digest = hashlib.sha256("\0".join(parts).encode()).hexdigest()[:48]
    return f"{scope}:{digest}"


def allow(session: Session, key: str, limit: int, window_s: float, now: float) -> bool:
    """Count one event under ``key`` in the transaction; True while the window's count is at
    most ``limit``. Atomic on SQLite and PostgreSQL: one UPDATE, or the INSERT of a new
    window (a concurrent first insert is retried as an update)."""
    window = math.floor(now / window_s) * window_s
    for _ in range(2):
        counted = session.execute(
            update(Throttle)
            .where(Throttle.key == key, Throttle.window_start == window)
            .values(count=Throttle.count + 1)
            .returning(Throttle.count)
        ).scalar_one_or_none()
        if counted is not None:
            return counted <= limit
        restarted = session.execute(
            update(Throttle)
            .where(Throttle.key == key, Throttle.window_start != window)
            .values(window_start=window, count=1)
            .returning(Throttle.count)
        ).scalar_one_or_none()
        if restarted is not None:
            return restarted <= limit
        try:
            with session.begin_nested():
                session.execute(insert(Throttle).values(key=key, window_start=window, count=1))
            return limit >= 1
        except IntegrityError:
            continue  # another process inserted it first: count on it
    return False
