"""The persistent FIFO queue: submit, cancel, move, pause, clear; each change one transaction.

Queued items hold the positions 1..N without gaps or repeats, also under concurrent calls:
every change is a write transaction (``factory.begin()``), which on SQLite holds the write
lock from its start (``db.engine.make_sessionmaker``) and elsewhere locks the queue table.
"""

from __future__ import annotations

import uuid
from typing import Any

from sqlalchemy import func, select, update
from sqlalchemy.orm import Session, sessionmaker

from vsl_lab.db.engine import lock_table
from vsl_lab.db.models import FINISHED_STATES, KeyValue, QueueItem, utcnow
from vsl_lab.errors import Conflict, Invalid, NotFound
from vsl_lab.rig.base import RigLimits
from vsl_lab.services import audit
from vsl_lab.services.events import EventBus
from vsl_lab.services.validation import RunBounds, check_specs
from vsl_lab.specs import ImpactSpec, MotionSpec

PAUSED_KEY = "queue_paused"


def item_event(item: QueueItem) -> dict[str, Any]:
    return {"item_id": item.id, "state": item.state, "position": item.position,
            "run_id": item.run_id, "kind": item.kind, "error": item.error}


def submit(factory: sessionmaker[Session], bus: EventBus, specs: list[MotionSpec | ImpactSpec],
           actor: str, limits: RigLimits, hic_max: float, batch: bool = False,
           bounds: RunBounds | None = None) -> list[QueueItem]:
    """Validate every spec, then append them all in one transaction (all or nothing)."""
    check_specs(specs, limits, hic_max, batch, bounds)
    batch_id = str(uuid.uuid4()) if batch else None
    with factory.begin() as session:
        lock_table(session, QueueItem.__tablename__)
        last = session.scalar(select(func.max(QueueItem.position))
                              .where(QueueItem.state == "queued")) or 0
        items = [QueueItem(position=last + 1 + i, state="queued", kind=spec.kind,
                           spec=spec.model_dump(mode="json"), batch_id=batch_id,
                           submitted_by=actor) for i, spec in enumerate(specs)]
        session.add_all(items)
        session.flush()
        ids = [it.id for it in items]
        target = (",".join(map(str, ids)) if len(ids) <= 3 or ids != list(
            range(ids[0], ids[-1] + 1)) else f"{ids[0]}-{ids[-1]}")
        audit.record(session, actor, "submit", target, batch_id=batch_id, count=len(items))
    for it in items:
        bus.publish("item", item_event(it))
    return items


def get(session: Session, item_id: int) -> QueueItem:
    item = session.get(QueueItem, item_id)
    if item is None:
        raise NotFound(f"no queue item with id {item_id}")
    return item


def active(session: Session) -> list[QueueItem]:
    """The running items (if any), then the queued ones in order."""
    queued = list(session.scalars(select(QueueItem).where(QueueItem.state == "queued")
                                  .order_by(QueueItem.position)))
    return running(session) + queued


def history(session: Session, limit: int, before_id: int | None) -> list[QueueItem]:
    q = select(QueueItem).where(QueueItem.state.in_(FINISHED_STATES))
    if before_id is not None:
        q = q.where(QueueItem.id < before_id)
    return list(session.scalars(q.order_by(QueueItem.id.desc()).limit(limit)))


def renumber(session: Session) -> None:
    """Give the queued items the positions 1..N in their order (inside a write transaction)."""
    lock_table(session, QueueItem.__tablename__)
    queued = session.scalars(select(QueueItem).where(QueueItem.state == "queued")
                             .order_by(QueueItem.position, QueueItem.id))
    for i, item in enumerate(queued, start=1):
        item.position = i


def claim_next(session: Session, worker_id: str) -> QueueItem | None:
    """Take the first queued item for ``worker_id`` (inside a write transaction): it becomes
    ``running`` and leaves the queue, whose positions close up.

    Atomic whatever the number of workers: the transaction holds SQLite's write lock from its
    start (``BEGIN IMMEDIATE``) or PostgreSQL's lock on the queue table, the row is read
    ``FOR UPDATE SKIP LOCKED`` on PostgreSQL, and the change is a conditional ``UPDATE …
    WHERE state = 'queued'`` that a second claimer could not match.
    """
    lock_table(session, QueueItem.__tablename__)
    q = (select(QueueItem.id, QueueItem.position).where(QueueItem.state == "queued")
         .order_by(QueueItem.position, QueueItem.id).limit(1))
    if session.get_bind().dialect.name == "postgresql":
        q = q.with_for_update(skip_locked=True)
    head = session.execute(q).first()
    if head is None:
        return None
    item_id, position = head
    claimed = session.execute(
        update(QueueItem).where(QueueItem.id == item_id, QueueItem.state == "queued")
        .values(state="running", position=None, started_at=utcnow(), worker_id=worker_id)
        .execution_options(synchronize_session=False))
    if int(getattr(claimed, "rowcount", 0) or 0) != 1:
        return None
    session.execute(update(QueueItem).where(QueueItem.state == "queued",
                                            QueueItem.position > (position or 0))
                    .values(position=QueueItem.position - 1)
                    .execution_options(synchronize_session=False))
    item = session.get(QueueItem, item_id, populate_existing=True)
    assert item is not None
    return item


def running(session: Session) -> list[QueueItem]:
    """The running items (one per busy worker), oldest first."""
    return list(session.scalars(select(QueueItem).where(QueueItem.state == "running")
                                .order_by(QueueItem.started_at, QueueItem.id)))


def cancel(factory: sessionmaker[Session], bus: EventBus, item_id: int, actor: str) -> QueueItem:
    with factory.begin() as session:
        lock_table(session, QueueItem.__tablename__)
        item = get(session, item_id)
        if item.state != "queued":
            raise Conflict(f"item {item_id} is {item.state}; only queued items can be cancelled"
                           + (" (abort the running one instead)" if item.state == "running"
                              else ""))
        item.state, item.position, item.finished_at = "cancelled", None, utcnow()
        session.flush()
        renumber(session)
        audit.record(session, actor, "cancel", str(item_id))
    bus.publish("item", item_event(item))
    return item


def move(factory: sessionmaker[Session], bus: EventBus, item_id: int, position: int,
         actor: str) -> QueueItem:
    if position < 1:
        raise Invalid(f"position must be ≥ 1, got {position}",
                      [{"path": "position", "message": "an integer ≥ 1"}])
    with factory.begin() as session:
        lock_table(session, QueueItem.__tablename__)
        item = get(session, item_id)
        if item.state != "queued":
            raise Conflict(f"item {item_id} is {item.state}; only queued items can be moved")
        others = [it for it in session.scalars(
            select(QueueItem).where(QueueItem.state == "queued", QueueItem.id != item_id)
            .order_by(QueueItem.position))]
        position = min(position, len(others) + 1)
        others.insert(position - 1, item)
        for i, it in enumerate(others, start=1):
            it.position = i
        audit.record(session, actor, "move", str(item_id), position=position)
    bus.publish("item", item_event(item))
    return item


def clear(factory: sessionmaker[Session], bus: EventBus, actor: str) -> int:
    """Cancel every queued item; returns how many."""
    with factory.begin() as session:
        ids = list(session.scalars(select(QueueItem.id).where(QueueItem.state == "queued")))
        if ids:
            session.execute(update(QueueItem).where(QueueItem.id.in_(ids))
                            .values(state="cancelled", position=None, finished_at=utcnow()))
        audit.record(session, actor, "clear", None, count=len(ids))
    bus.publish("queue", {"cleared": len(ids)})
    return len(ids)


def is_paused(session: Session) -> bool:
    row = session.get(KeyValue, PAUSED_KEY)
    return bool(row and row.value)


def set_paused(factory: sessionmaker[Session], bus: EventBus, paused: bool, actor: str) -> None:
    with factory.begin() as session:
        lock_table(session, KeyValue.__tablename__)  # two API processes may create it at once
        row = session.get(KeyValue, PAUSED_KEY)
        if row is None:
            session.add(KeyValue(key=PAUSED_KEY, value=paused))
        else:
            row.value = paused
        audit.record(session, actor, "pause" if paused else "resume")
    bus.publish("queue", {"paused": paused})
