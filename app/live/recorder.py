"""The recorder: every write of every live session, committed in groups.

A session awaits ``write(op)``; the op runs inside the next group's transaction, and the
await returns once that transaction has committed. This is what lets the live driver commit
a step before sending it and a key press before acknowledging it, while a server with many
sessions pays for one commit per few milliseconds rather than one per row. If a group fails,
its ops are retried one by one, so one bad row never loses the others' data.

The rows of the step loop's hot path (steps, credits, key presses, "shown" reports and
connection events) come as ``Rows``: plain dicts for one Core statement, sent to the
database as a single executemany (on PostgreSQL, a ``COPY`` for inserts) per statement per
group instead of one ORM flush per row, inserts before updates, so every update finds the
row it updates. Each such statement is compiled once for the database's dialect and run
straight on the driver's cursor (no ORM session, no per-row parameter processing: the rows
hold only ints, floats, bools, strings and None, which every driver takes as they are): at
500 participants this took about a third off the server's CPU time. They are committed in
their own transaction, ahead of the ORM ops (taking a lease and opening a run; a phase
change), which have their own lane: on PostgreSQL the two commit side by side; on SQLite
(one writer) a single lane alternates a commit of all pending rows with one ops transaction
of at most about ``op_budget_s``. Either way a burst of participants changing phase never
holds up everyone's steps. No writer depends on another writer's pending entry (each awaits
its own writes in order), and each lane commits in the order written, so this reordering
across writers changes nothing that is stored (events carry the time they happened).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from collections import deque
from collections.abc import Awaitable, Callable, Sequence
from dataclasses import dataclass
from operator import itemgetter
from typing import Any

from sqlalchemy import Connection, Dialect, Executable, Insert
from sqlalchemy.orm import Session

from app.live.write_health import WriteHealth, database_away
from app.metrics import ServerMetrics
from kermitbot.study.database import Database

log = logging.getLogger(__name__)

Op = Callable[[Session], Any]


@dataclass(frozen=True)
class Rows:
    """Parameter sets for one Core statement; ``order`` 0 for inserts, 1 for updates."""

    statement: Executable
    rows: Sequence[dict[str, Any]]
    order: int = 0


Entry = Op | tuple[Rows, ...]


def _tuples(order: Sequence[str]) -> Callable[[dict[str, Any]], tuple[Any, ...]]:
    getter = itemgetter(*order)
    if len(order) == 1:
        return lambda row: (getter(row),)
    return getter


class DriverStatements:
    """The hot path's statements compiled once each for one dialect, executed as one
    ``executemany`` on the driver's cursor; on PostgreSQL (psycopg) inserts go as one
    ``COPY … FROM STDIN`` each instead, whose rows the driver encodes in its C code (cheaper
    per step than executemany: README, *Benchmarks*)."""

    def __init__(self, dialect: Dialect) -> None:
        self.dialect = dialect
        self.copies_inserts = dialect.name == "postgresql" and dialect.driver == "psycopg"
        # by id, holding the statement so that its id is never reused for another
        self._compiled: dict[
            int, tuple[Executable, str, Callable[[dict[str, Any]], Any] | None, bool]
        ] = {}

    def _compile(
        self, statement: Executable, keys: list[str]
    ) -> tuple[str, Callable[[dict[str, Any]], Any] | None, bool]:
        """(SQL, row to parameters or None for the dicts as they are, whether it is a COPY)."""
        if self.copies_inserts and isinstance(statement, Insert):
            quote = self.dialect.identifier_preparer.quote
            table = statement.table
            columns = ", ".join(quote(table.c[key].name) for key in keys)
            name = quote(table.name)
            return f"COPY {name} ({columns}) FROM STDIN", _tuples(keys), True
        compiled = statement.compile(dialect=self.dialect, column_keys=keys)  # type: ignore[attr-defined]
        order = compiled.positiontup
        if not order:  # named parameters (psycopg): the dicts go as they are
            return str(compiled), None, False
        return str(compiled), _tuples(order), False

    def execute(
        self, connection: Connection, batches: list[tuple[Rows, list[dict[str, Any]]]]
    ) -> None:
        cursor = connection.connection.cursor()
        try:
            for rows, params in sorted(batches, key=lambda batch: batch[0].order):
                if not params:
                    continue
                key = id(rows.statement)
                if key not in self._compiled:
                    # every row of a statement has the same keys (one row builder each)
                    sql, getter, copy = self._compile(rows.statement, list(params[0]))
                    self._compiled[key] = (rows.statement, sql, getter, copy)
                _, sql, as_parameters, copy = self._compiled[key]
                if copy:
                    assert as_parameters is not None  # a COPY takes rows as tuples
                    with cursor.copy(sql) as rows_in:
                        for row in params:
                            rows_in.write_row(as_parameters(row))
                    continue
                cursor.executemany(
                    sql, params if as_parameters is None else list(map(as_parameters, params))
                )
        finally:
            cursor.close()


def gather_rows(entries: Sequence[Entry]) -> list[tuple[Rows, list[dict[str, Any]]]]:
    """All rows of a group, joined per statement, in their order of arrival."""
    batches: dict[int, tuple[Rows, list[dict[str, Any]]]] = {}
    for entry in entries:
        assert isinstance(entry, tuple)
        for rows in entry:
            batches.setdefault(id(rows.statement), (rows, []))[1].extend(rows.rows)
    return list(batches.values())


class Recorder:
    def __init__(
        self, db: Database, group_window_s: float = 0.002, metrics: ServerMetrics | None = None
    ) -> None:
        self.db = db
        self.metrics = metrics or ServerMetrics()
        self.health = WriteHealth()
        self.group_window_s = group_window_s
        self._driver = DriverStatements(db.engine.dialect)
        self._rows: list[tuple[Entry, asyncio.Future[Any]]] = []
        self._ops: list[tuple[Entry, asyncio.Future[Any]]] = []
        self.op_budget_s = 0.010
        """An ops transaction stops taking ops after this long; the rest go in the next."""
        self._rows_connection: Connection | None = None
        """The rows lane's own connection, held from one group to the next."""
        self._rows_wake: asyncio.Event | None = None
        self._ops_wake: asyncio.Event | None = None
        self._tasks: list[asyncio.Task[None]] = []
        self._stopping = False
        self.commits = 0
        self.ops_written = 0
        self.commit_ms: deque[float] = deque(maxlen=100_000)
        """How long recent commits took (for the operator)."""

    async def start(self) -> None:
        if self.db.is_sqlite:
            # One writer at a time: one lane, alternating a commit of all pending rows with
            # one ops transaction of about ``op_budget_s`` (measured faster than two lanes
            # taking turns, and never left waiting in SQLite's busy handler).
            self._rows_wake = self._ops_wake = asyncio.Event()
            self._tasks = [asyncio.create_task(self._lane(self._rows_wake, self._flush))]
            return
        # PostgreSQL: the two lanes commit side by side, each in its own transaction
        self._rows_wake, self._ops_wake = asyncio.Event(), asyncio.Event()
        self._tasks = [
            asyncio.create_task(self._lane(self._rows_wake, self._flush_rows), name="rows"),
            asyncio.create_task(self._lane(self._ops_wake, self._flush_ops), name="ops"),
        ]

    async def stop(self) -> None:
        """Write everything still pending, then stop (a commit in flight is never cut off)."""
        if not self._tasks or self._rows_wake is None or self._ops_wake is None:
            return
        self._stopping = True
        self._rows_wake.set()
        self._ops_wake.set()
        await asyncio.gather(*self._tasks)
        self._tasks = []
        await self._flush()
        if self._rows_connection is not None:
            await asyncio.to_thread(self._rows_connection.close)
            self._rows_connection = None

    async def write(self, op: Op) -> Any:
        """Run ``op(session)`` in the next group commit; returns its result once committed."""
        return await self._submit(op)

    async def write_rows(self, *rows: Rows) -> None:
        """Write the rows in the next group commit; returns once committed."""
        await self._submit(rows)

    def submit_rows(self, *rows: Rows) -> asyncio.Future[None]:
        """``write_rows`` for a caller that cannot await (a timed callback): the rows go in
        the next group commit; the future is done once they are committed (or failed)."""
        return self._submit(rows)

    def _submit(self, entry: Entry) -> asyncio.Future[Any]:
        if not self._tasks or self._rows_wake is None or self._ops_wake is None:
            return asyncio.ensure_future(asyncio.to_thread(self._run_alone, entry))
        future: asyncio.Future[Any] = asyncio.get_running_loop().create_future()
        if isinstance(entry, tuple):
            self._rows.append((entry, future))
            self._rows_wake.set()
        else:
            self._ops.append((entry, future))
            self._ops_wake.set()
        return future

    async def _lane(self, wake: asyncio.Event, flush: Callable[[], Awaitable[None]]) -> None:
        while not self._stopping:
            await wake.wait()
            if self.group_window_s:
                await asyncio.sleep(self.group_window_s)
            wake.clear()
            await flush()

    async def _commit_rows_once(self) -> None:
        rows, self._rows = self._rows, []
        if rows:
            results = await asyncio.to_thread(self._commit_group, [e for e, _ in rows])
            _settle(rows, results)

    async def _commit_ops_once(self) -> None:
        ops, self._ops = self._ops, []
        if ops:
            results = await asyncio.to_thread(self._commit_ops, [e for e, _ in ops])
            _settle(ops[: len(results)], results)
            self._ops = ops[len(results) :] + self._ops  # over budget: next turn, in order

    async def _flush_rows(self) -> None:
        while self._rows:
            await self._commit_rows_once()

    async def _flush_ops(self) -> None:
        while self._ops:
            await self._commit_ops_once()

    async def _flush(self) -> None:
        """Commit everything pending, alternating all rows with one budget of ops."""
        while self._rows or self._ops:
            await self._commit_rows_once()
            await self._commit_ops_once()

    def _commit_group(self, entries: list[Entry]) -> list[tuple[bool, Any]]:
        """One transaction of rows only, on the driver's cursor."""
        began = time.perf_counter()
        try:
            self._commit_on_held_connection(gather_rows(entries))
            self._committed(began)
            self.ops_written += len(entries)
            return [(True, None)] * len(entries)
        except Exception as error:
            self._group_failed(error, len(entries))
        return self._each_alone(entries)

    def _committed(self, began: float) -> None:
        seconds = time.perf_counter() - began
        self.commit_ms.append(seconds * 1000)
        self.metrics.commit.observe(seconds)
        self.commits += 1
        self.health.succeeded()

    def _group_failed(self, error: Exception, entries: int) -> None:
        if self.health.current is None:  # the first of an outage, with its traceback
            log.warning(
                "group commit of %d entries failed; retrying one by one", entries, exc_info=error
            )
        self.metrics.write_retries.labels(kind="group").inc()
        if database_away(error):
            self.health.failed(error)

    def _commit_on_held_connection(self, batches: list[tuple[Rows, list[dict[str, Any]]]]) -> None:
        """One transaction on the lane's held connection: a group pays for no pool checkout,
        liveness ping or reset, which at hundreds of groups a second is CPU the event loop
        wants. A failed group drops the connection (it may be broken): the entries are
        retried alone on pooled connections, and the next group opens a fresh one."""
        connection = self._rows_connection
        if connection is None:
            connection = self._rows_connection = self.db.engine.connect()
        try:
            with connection.begin():
                self._driver.execute(connection, batches)
        except Exception:
            self._rows_connection = None
            with contextlib.suppress(Exception):
                connection.invalidate()
            raise

    def _commit_ops(self, ops: list[Entry]) -> list[tuple[bool, Any]]:
        """Run ops in one transaction until the budget is spent; results of those run."""
        began = time.perf_counter()
        taken: list[Entry] = []
        try:
            with self.db.transaction() as session:
                values = []
                for op in ops:
                    assert not isinstance(op, tuple)  # rows have their own lane
                    taken.append(op)
                    values.append(op(session))
                    if time.perf_counter() - began > self.op_budget_s:
                        break
            self._committed(began)
            self.ops_written += len(taken)
            return [(True, v) for v in values]
        except Exception as error:
            self._group_failed(error, len(taken))
        return self._each_alone(taken)

    def _each_alone(self, entries: list[Entry]) -> list[tuple[bool, Any]]:
        results: list[tuple[bool, Any]] = []
        for entry in entries:
            try:
                results.append((True, self._run_alone(entry)))
            except Exception as error:  # reported to the entry's own writer
                self.metrics.write_failures.inc()
                if database_away(error):
                    self.health.failed(error)
                results.append((False, error))
        return results

    def _run_alone(self, entry: Entry) -> Any:
        began = time.perf_counter()
        if isinstance(entry, tuple):
            with self.db.engine.begin() as connection:
                self._driver.execute(connection, gather_rows([entry]))
            value = None
        else:
            with self.db.transaction() as session:
                value = entry(session)
        self._committed(began)
        self.ops_written += 1
        return value


def _settle(
    batch: list[tuple[Entry, asyncio.Future[Any]]], results: list[tuple[bool, Any]]
) -> None:
    for (_, future), (ok, value) in zip(batch, results, strict=True):
        if future.done():
            continue
        if ok:
            future.set_result(value)
        else:
            future.set_exception(value)
