"""What bars claims around an e-stop, in the database: the queue's pause and the e-stop's
in-flight marker, written before any worker is sent the e-stop, read by every claim.

An e-stop first commits, in one transaction (:func:`pause_for_estop`), the queue's pause and
a marker "an e-stop is in flight until T" (T: its answer's deadline, on the lease clock
``leases.db_now``); only then does it read the live workers and send each its command. So a
worker either sees the pause (it registered, woke or claimed after that commit) or is among
those the e-stop reads and commands (it was there before): none gets neither. A claim reads
both again once it holds the queue's lock (:func:`claims_barred`), with this worker's own
unanswered e-stop, and does not start while any holds. Once the e-stop has answered,
:func:`estop_answered` writes the pause again (it may not have been written in time) and
ends the marker; a marker whose e-stop never answered (its process died) ends at T. The
pause stays until an operator resumes.
"""

from __future__ import annotations

from datetime import datetime, timedelta
from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session, sessionmaker

from vsl_lab.db.engine import lock_table
from vsl_lab.db.models import KeyValue
from vsl_lab.services import audit, leases
from vsl_lab.services.events import EventBus
from vsl_lab.services.queue import PAUSED_KEY, is_paused_now

IN_FLIGHT_KEY = "estop_in_flight"


def _put(session: Session, key: str, value: Any) -> None:
    row = session.get(KeyValue, key)
    if row is None:
        session.add(KeyValue(key=key, value=value))
    else:
        row.value = value


def _pause(session: Session, actor: str) -> None:
    lock_table(session, KeyValue.__tablename__)  # two API processes may create it at once
    if not is_paused_now(session):
        _put(session, PAUSED_KEY, True)
        audit.record(session, actor, "pause", None, reason="e-stop")


def pause_for_estop(session: Session, actor: str, token: str, in_flight_s: float) -> None:
    """Pause the queue and mark the e-stop ``token`` in flight for ``in_flight_s`` [s] (inside
    the caller's write transaction, which must commit before any worker is read or told)."""
    _pause(session, actor)
    until = leases.db_now(session) + timedelta(seconds=in_flight_s)
    _put(session, IN_FLIGHT_KEY, {"token": token, "by": actor, "until": until.isoformat()})


def estop_answered(factory: sessionmaker[Session], bus: EventBus, actor: str,
                   token: str) -> None:
    """The e-stop ``token`` has answered: the queue paused (again), its marker ended."""
    with factory.begin() as session:
        _pause(session, actor)
        row = session.get(KeyValue, IN_FLIGHT_KEY)
        if row is not None and isinstance(row.value, dict) and row.value.get("token") == token:
            session.delete(row)
    bus.publish("queue", {"paused": True})


def in_flight(session: Session) -> bool:
    """Whether an e-stop is in flight (read from the database, not the session's copy)."""
    value = session.scalar(select(KeyValue.value).where(KeyValue.key == IN_FLIGHT_KEY))
    if not isinstance(value, dict) or "until" not in value:
        return False
    return datetime.fromisoformat(str(value["until"])) > leases.db_now(session)


def claims_barred(session: Session, worker_id: str) -> str | None:
    """Why ``worker_id`` must not start a claim now (None: nothing bars it): the queue is
    paused, an e-stop is in flight, or this worker has an e-stop it has not answered yet.
    Read by a claim once it holds the queue's lock."""
    if is_paused_now(session):
        return "the queue is paused"
    if in_flight(session):
        return "an e-stop is in flight"
    if leases.has_pending(session, worker_id, leases.CommandAction.ESTOP):
        return "this worker has an e-stop to obey"
    return None
