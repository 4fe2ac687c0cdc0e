"""What an operator watches on a running server, in Prometheus' text format at ``/metrics``.

Each server process keeps its own metrics (Prometheus scrapes every process at its own
address); one registry per app, so the tests' many apps never share counts.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Iterator
from typing import TYPE_CHECKING, TypeVar

from prometheus_client import CollectorRegistry, Counter, Histogram, generate_latest
from prometheus_client.core import GaugeMetricFamily, Metric
from prometheus_client.registry import Collector

if TYPE_CHECKING:
    from app.live.manager import SessionManager

T = TypeVar("T")

CONTENT_TYPE = "text/plain; version=0.0.4; charset=utf-8"

# Lateness and commit times matter from a millisecond up: the step period is 800 ms, and the
# protocol's promise is a step within 20 ms of its time at the 99th percentile.
MILLISECOND_BUCKETS = (0.001, 0.002, 0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 1.0, 2.0, 5.0)
PLANNING_BUCKETS = (0.0001, 0.0005, 0.001, 0.002, 0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.5)


class ServerMetrics:
    """The counters and histograms the live driver and the recorder feed."""

    def __init__(self) -> None:
        self.registry = CollectorRegistry()
        registry = self.registry
        self.step_lateness = Histogram(
            "kermitbot_step_send_lateness_seconds",
            "How late each step was sent against its schedule.",
            buckets=MILLISECOND_BUCKETS,
            registry=registry,
        )
        self.commit = Histogram(
            "kermitbot_commit_seconds",
            "How long each group commit of the live driver's writes took.",
            buckets=MILLISECOND_BUCKETS,
            registry=registry,
        )
        self.write_retries = Counter(
            "kermitbot_write_retries",
            "Writes tried again after a failure: 'group' (a group commit failed and its "
            "entries were written one by one), 'step' (a step written again after back-off).",
            ["kind"],
            registry=registry,
        )
        self.write_failures = Counter(
            "kermitbot_write_failures",
            "Writes that failed, each reported to its writer (a press or report is then "
            "neither acknowledged nor forgotten: the page sends it again).",
            registry=registry,
        )
        self.refusals = Counter(
            "kermitbot_refusals",
            "Requests and messages refused, by the reason the client is given.",
            ["reason"],
            registry=registry,
        )
        self.planning = Histogram(
            "kermitbot_planning_seconds",
            "How long choosing a step took (the agent's planning included).",
            buckets=PLANNING_BUCKETS,
            registry=registry,
        )
        self._manager: SessionManager | None = None
        registry.register(_LiveSessions(self))

    def watch(self, manager: SessionManager) -> None:
        """Count ``manager``'s live sessions by phase at each scrape."""
        self._manager = manager

    def live_phases(self) -> Iterator[str]:
        manager = self._manager
        if manager is None:
            return
        for session in list(manager.sessions.values()):
            if not session.closed:
                yield session.phase or "none"

    def refused(self, reason: str) -> None:
        self.refusals.labels(reason=reason).inc()

    def timed_planning(self, plan: Callable[[], T]) -> Callable[[], T]:
        """``plan`` that records how long it took (for a planning thread)."""

        def timed() -> T:
            began = time.perf_counter()
            try:
                return plan()
            finally:
                self.planning.observe(time.perf_counter() - began)

        return timed

    def exposition(self) -> bytes:
        return generate_latest(self.registry)


class _LiveSessions(Collector):
    """``kermitbot_live_sessions{phase}``, read from the session manager when scraped."""

    def __init__(self, metrics: ServerMetrics) -> None:
        self.metrics = metrics

    def collect(self) -> Iterable[Metric]:
        family = GaugeMetricFamily(
            "kermitbot_live_sessions",
            "Participants' live sessions this process drives, by phase.",
            labels=["phase"],
        )
        counts: dict[str, int] = dict.fromkeys(("control", "practice", "training"), 0)
        for phase in self.metrics.live_phases():
            counts[phase] = counts.get(phase, 0) + 1
        for phase, count in sorted(counts.items()):
            family.add_metric([phase], count)
        yield family
