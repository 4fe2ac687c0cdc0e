"""A token bucket: how many messages a participant may send a second."""

from __future__ import annotations

import time


class TokenBucket:
    """Messages per second, with a burst of twice the rate."""

    def __init__(self, rate: float) -> None:
        self.rate = rate
        self.capacity = 2 * rate
        self.tokens = self.capacity
        self.updated = time.monotonic()
        self.dropped = 0
        self.reported_at = 0.0

    def take(self) -> bool:
        now = time.monotonic()
        self.tokens = min(self.capacity, self.tokens + (now - self.updated) * self.rate)
        self.updated = now
        if self.tokens >= 1:
            self.tokens -= 1
            return True
        self.dropped += 1
        return False

    def should_report(self) -> bool:
        """At most one error reply (and record) per second while a flood lasts."""
        now = time.monotonic()
        if now - self.reported_at >= 1.0:
            self.reported_at = now
            return True
        return False
