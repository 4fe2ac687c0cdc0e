"""An outage of database writes: from the first failure to the first success a quiet time
after the last failure (a success between failures, as on a full disk, is no recovery)."""

from __future__ import annotations

from sqlalchemy.exc import DataError, IntegrityError, InterfaceError, OperationalError

from app.live.write_health import QUIET_S, WriteHealth, database_away, reason_of

FULL = OperationalError("INSERT INTO steps …", {}, Exception("database or disk is full"))


def test_an_outage_lasts_from_the_first_failure_to_a_success_after_a_quiet_time() -> None:
    now = [1000.0]
    health = WriteHealth(clock=lambda: now[0])
    health.succeeded()
    assert health.current is None and not health.outages
    health.failed(FULL)
    now[0] += 1.0
    health.succeeded()  # between failures: still failing
    health.failed(FULL)
    now[0] += QUIET_S / 2
    health.succeeded()
    assert health.current is not None and health.current.failures == 2
    now[0] += QUIET_S / 2
    health.succeeded()  # a quiet time after the last failure
    assert health.current is None
    (outage,) = health.outages
    assert (outage.began, outage.ended, outage.failures) == (1000.0, 1000.0 + 1 + QUIET_S, 2)
    assert outage.reason == "database or disk is full"
    health.failed(FULL)  # a new outage, kept beside the last
    assert len(health.outages) == 2 and health.current is health.outages[-1]


def test_the_reason_is_the_drivers_words_on_one_line() -> None:
    error = OperationalError("SELECT 1", {}, Exception("connection refused\n\tIs the server up?"))
    assert reason_of(error) == "connection refused Is the server up?"
    assert len(reason_of(Exception("x" * 1000))) == 240


def test_only_a_database_that_takes_no_writes_is_an_outage() -> None:
    assert database_away(FULL)
    assert database_away(InterfaceError("SELECT 1", {}, Exception("connection already closed")))
    refused_row = IntegrityError("INSERT", {}, Exception("UNIQUE constraint failed"))
    assert not database_away(refused_row)
    assert not database_away(DataError("INSERT", {}, Exception("NUL character")))
    assert not database_away(ValueError("not the database"))
