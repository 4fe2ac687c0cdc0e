"""Session leases: one server process at a time drives a participant's live session.

Several server processes may share one database (behind a proxy that routes each
participant's requests to one of them). A process takes a participant's lease when the
participant connects (or reconnects) and renews it while the socket is open; it releases its
leases when it stops. If it dies, its leases lapse after ``ttl`` seconds and the participant's
client, reconnecting by itself, is taken over by whichever process it reaches, which rebuilds
the session from the log. A process that finds its lease taken drops its copy of the session.

Every function runs inside the caller's transaction. Times are Unix seconds from the
caller's clock, passed in, so the servers' clocks must agree to well within ``ttl``.
"""

from __future__ import annotations

import os
import secrets
import socket
from collections.abc import Collection

from sqlalchemy import case, delete, or_, select, update
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from kermitbot.study.models import SessionLease


def new_owner_id(seat: str | None = None) -> str:
    """This process's name in the leases: host, pid and a random part (pids are reused);
    a server process listening on a port begins with its seat, ``host:address:port/``
    (``seat_of``)."""
    process = f"{os.getpid()}:{secrets.token_hex(4)}"
    return f"{seat}/{process}" if seat else f"{socket.gethostname()[:60]}:{process}"


def seat_of(address: str, port: int) -> str:
    """Where a server process listens: one process at a time on a machine's address and
    port, so a process that starts there succeeds whichever was there before. The address
    counts as well as the machine's name: hosts that share a name (containers, network
    namespaces) are told apart by the address each listens on."""
    return f"{socket.gethostname()[:30]}:{address[:39]}:{port}"  # fits the lease's owner


def take_over_seat(session: Session, owner: str, seat: str) -> int:
    """Let the leases of this seat's earlier processes go at once: a server restarted after a
    crash serves its participants without waiting for its own dead leases to lapse. Returns
    how many."""
    taken = session.execute(
        update(SessionLease)
        .where(
            SessionLease.owner.startswith(f"{seat}/", autoescape=True),
            SessionLease.owner != owner,
            SessionLease.expires_at > 0.0,
        )
        .values(expires_at=0.0)
    )
    return int(taken.rowcount)  # type: ignore[attr-defined]


class LeaseHeldError(Exception):
    """Another live process owns the participant's session."""

    def __init__(self, owner: str, expires_in: float) -> None:
        super().__init__(f"owned by {owner} for another {expires_in:.1f} s")
        self.owner = owner
        self.expires_in = expires_in


def acquire(
    session: Session, participant_id: int, owner: str, ttl: float, now: float
) -> int | LeaseHeldError:
    """Take or renew the lease; returns its epoch, or (not raises, so that a refusal never
    aborts the group commit it runs in) a ``LeaseHeldError`` if another process holds it
    unexpired. One conditional UPDATE, so two processes never both win."""
    mine = SessionLease.owner == owner
    taken = session.execute(
        update(SessionLease)
        .where(
            SessionLease.participant_id == participant_id,
            or_(mine, SessionLease.expires_at <= now),
        )
        .values(
            owner=owner,
            expires_at=now + ttl,
            epoch=case((mine, SessionLease.epoch), else_=SessionLease.epoch + 1),
        )
        .returning(SessionLease.epoch)
    ).scalar()
    if taken is not None:
        return int(taken)
    lease = session.get(SessionLease, participant_id, populate_existing=True)
    if lease is not None:
        return LeaseHeldError(lease.owner, lease.expires_at - now)
    try:
        with session.begin_nested():
            session.add(
                SessionLease(
                    participant_id=participant_id, owner=owner, expires_at=now + ttl, epoch=1
                )
            )
    except IntegrityError:  # another process inserted it first: decide on its row
        return acquire(session, participant_id, owner, ttl, now)
    return 1


def renew(
    session: Session, owner: str, participant_ids: Collection[int], ttl: float, now: float
) -> set[int]:
    """Extend this process's leases on ``participant_ids``; returns those it still owns."""
    if not participant_ids:
        return set()
    ids = list(participant_ids)
    session.execute(
        update(SessionLease)
        .where(SessionLease.owner == owner, SessionLease.participant_id.in_(ids))
        .values(expires_at=now + ttl)
    )
    owned = session.scalars(
        select(SessionLease.participant_id).where(
            SessionLease.owner == owner, SessionLease.participant_id.in_(ids)
        )
    )
    return set(owned)


def release(session: Session, owner: str, participant_ids: Collection[int] | None = None) -> None:
    """Let the leases go at once (at a clean stop, or when a session ends)."""
    statement = update(SessionLease).where(SessionLease.owner == owner).values(expires_at=0.0)
    if participant_ids is not None:
        statement = statement.where(SessionLease.participant_id.in_(list(participant_ids)))
    session.execute(statement)


def live_owner(session: Session, participant_id: int, now: float) -> str | None:
    """The process that owns the participant's session now, if any."""
    lease = session.get(SessionLease, participant_id)
    return lease.owner if lease is not None and lease.expires_at > now else None


def forget(session: Session, participant_id: int) -> None:
    session.execute(delete(SessionLease).where(SessionLease.participant_id == participant_id))
