"""The persistent FIFO queue: submit, cancel, move, pause, clear; each change one transaction.

Queued items hold consecutive positions k+1..k+N without gaps or repeats, also under concurrent
calls: every change is a write transaction (``factory.begin()``), which on SQLite holds the
write lock from its start (``db.engine.make_sessionmaker``) and elsewhere locks the queue table.
A claim takes the head and touches only its row (k grows by one), so claiming costs the same
whatever the queue's length; a cancel or a move renumbers the queue 1..N (k = 0). What the API
shows as an item's position is its place in the queue, 1 = next: the stored position − k
(:func:`offset`, :func:`place`). Positions are NULL exactly when an item is not queued.
"""

from __future__ import annotations

import uuid
from collections.abc import Callable
from concurrent.futures import Executor
from typing import Any

from pydantic import TypeAdapter, ValidationError
from sqlalchemy import Select, func, select, update
from sqlalchemy.orm import Session, sessionmaker

from vsl_lab.db.engine import lock_table
from vsl_lab.db.models import KeyValue, QueueItem, utcnow
from vsl_lab.db.states import FINISHED_STATES
from vsl_lab.errors import Conflict, Invalid, NotFound
from vsl_lab.rig.base import RigLimits
from vsl_lab.services import audit
from vsl_lab.services.events import EventBus
from vsl_lab.services.validation import ActiveModel, RunBounds, check_specs
from vsl_lab.specs import ExperimentSpec, ImpactSpec, MotionSpec

PAUSED_KEY = "queue_paused"
SPEC_ADAPTER: TypeAdapter[MotionSpec | ImpactSpec] = TypeAdapter(ExperimentSpec)


ItemsEnded = Callable[[Session, list[QueueItem]], None]
_ENDED: list[ItemsEnded] = []


def on_items_ended(listener: ItemsEnded) -> None:
    """Call ``listener(session, items)`` inside every transaction that ends items other than
    by their own worker — :func:`cancel`, :func:`clear`, and the recovery of a dead worker's
    items (``services.recovery``) — so that a record tied to an item (a calibration, say)
    ends with it. The items carry their final state; the listener must not commit."""
    if listener not in _ENDED:
        _ENDED.append(listener)


def items_ended(session: Session, items: list[QueueItem]) -> None:
    """Tell the :func:`on_items_ended` listeners (inside the caller's transaction)."""
    if items:
        for listener in list(_ENDED):
            listener(session, items)


def item_event(item: QueueItem, offset: int = 0) -> dict[str, Any]:
    """The ``item`` event of an item (``offset``: the queue's, see :func:`offset`)."""
    return {"item_id": item.id, "state": item.state, "position": place(item, offset),
            "run_id": item.run_id, "kind": item.kind, "error": item.error,
            "progress": item.progress}


def _by_position(q: Select[Any]) -> Select[Any]:
    """Queued items, read along the position index: the state is tested on each row found
    (wrapped, so that no planner takes the state index instead, which would read every queued
    row and sort them — SQLite's choice without statistics)."""
    return q.where(QueueItem.position.is_not(None),
                   func.coalesce(QueueItem.state, "") == "queued")


def offset(session: Session) -> int:
    """k: the stored position of the queue's head, less one (0 when the queue is empty)."""
    head = session.scalar(_by_position(select(QueueItem.position))
                          .order_by(QueueItem.position).limit(1))
    return int(head) - 1 if head is not None else 0


def offset_of(items: list[QueueItem]) -> int:
    """:func:`offset` of the moment ``items`` (an :func:`active` read) were read: their
    places are then 1..N among themselves (a second statement could see the head claimed
    since, and number them from 2)."""
    return min((it.position for it in items if it.state == "queued" and it.position is not None),
               default=1) - 1


def place(item: QueueItem, offset: int) -> int | None:
    """The item's place in the queue (1 = next), None when it is not queued."""
    if item.state != "queued" or item.position is None:
        return None
    return item.position - offset


def submit(factory: sessionmaker[Session], bus: EventBus, specs: list[MotionSpec | ImpactSpec],
           actor: str, limits: RigLimits, hic_max: float, batch: bool = False,
           bounds: RunBounds | None = None, audit_action: str = "submit",
           audit_extra: dict[str, Any] | None = None,
           executor: Executor | None = None,
           model: ActiveModel | None = None) -> list[QueueItem]:
    """Validate every spec (predicting with ``model``, the lab's active calibration; None:
    the nominal model), then append them all in one transaction (all or nothing)."""
    check_specs(specs, limits, hic_max, batch, bounds, executor=executor, model=model)
    return append(factory, bus, specs, actor, str(uuid.uuid4()) if batch else None,
                  audit_action, audit_extra)


def append(factory: sessionmaker[Session], bus: EventBus, specs: list[MotionSpec | ImpactSpec],
           actor: str, batch_id: str | None, audit_action: str = "submit",
           audit_extra: dict[str, Any] | None = None,
           also: Callable[[Session, list[QueueItem]], None] | None = None) -> list[QueueItem]:
    """Append checked specs to the queue in one transaction (all or nothing); ``also(session,
    items)`` runs inside it, after the items have their ids."""
    with factory.begin() as session:
        lock_table(session, QueueItem.__tablename__)
        last = session.scalar(_by_position(select(QueueItem.position))
                              .order_by(QueueItem.position.desc()).limit(1)) or 0
        items = [QueueItem(position=last + 1 + i, state="queued", kind=spec.kind,
                           spec=spec.model_dump(mode="json"), batch_id=batch_id,
                           submitted_by=actor) for i, spec in enumerate(specs)]
        session.add_all(items)
        session.flush()
        k = offset(session)
        ids = [it.id for it in items]
        target = (",".join(map(str, ids)) if len(ids) <= 3 or ids != list(
            range(ids[0], ids[-1] + 1)) else f"{ids[0]}-{ids[-1]}")
        audit.record(session, actor, audit_action, target, batch_id=batch_id, count=len(items),
                     **(audit_extra or {}))
        if also is not None:
            also(session, items)
    for it in items:
        bus.publish("item", item_event(it, k))
    return items


def resubmit(factory: sessionmaker[Session], bus: EventBus, item_id: int,
             spec: MotionSpec | ImpactSpec | None, actor: str, limits: RigLimits,
             hic_max: float, bounds: RunBounds | None = None,
             model: ActiveModel | None = None) -> QueueItem:
    """Queue a new item with the spec of item ``item_id`` (any state), or with ``spec`` (an
    edited copy); checked by the interlock as any submission. The audit log records the
    source item."""
    if spec is None:
        with factory() as session:
            source = get(session, item_id)
            try:
                spec = SPEC_ADAPTER.validate_python(source.spec)
            except ValidationError as exc:
                raise Conflict(f"item {item_id}'s spec is not valid any more "
                               f"({exc.errors()[0]['msg']}); resubmit it with an edited spec"
                               ) from exc
    else:
        with factory() as session:
            get(session, item_id)  # 404 for an unknown item
    (item,) = submit(factory, bus, [spec], actor, limits, hic_max, bounds=bounds, model=model,
                     audit_action="resubmit", audit_extra={"source_item_id": item_id})
    return item


def get(session: Session, item_id: int) -> QueueItem:
    item = session.get(QueueItem, item_id)
    if item is None:
        raise NotFound(f"no queue item with id {item_id}")
    return item


def active(session: Session) -> list[QueueItem]:
    """The running items (if any, oldest first), then the queued ones in order — read in one
    statement: two (queued, then running) could both list an item claimed between them, as
    PostgreSQL's read-committed statements see different moments."""
    rows = list(session.scalars(select(QueueItem).where(QueueItem.state.in_(("running",
                                                                              "queued")))))
    run = sorted((it for it in rows if it.state == "running"),
                 key=lambda it: (it.started_at or utcnow(), it.id))
    return run + sorted((it for it in rows if it.state == "queued"),
                        key=lambda it: (it.position if it.position is not None else 0, it.id))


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


def claim_next(session: Session, worker_id: str, limit: int = 1) -> list[QueueItem]:
    """Take the first ``limit`` queued items, in order, for ``worker_id`` (inside a write
    transaction): they become ``running`` and leave the queue. Only their rows change (the
    rest keep their positions; see the module's docstring), so a claim costs the same at any
    queue length.

    Atomic whatever the number of workers: the transaction holds SQLite's write lock from its
    start (``BEGIN IMMEDIATE``) or PostgreSQL's lock on the queue table, the rows are read
    ``FOR UPDATE SKIP LOCKED`` on PostgreSQL, and the change is a conditional ``UPDATE …
    WHERE state = 'queued'``: an item a second claimer took is not among those returned.
    """
    lock_table(session, QueueItem.__tablename__)
    q = _by_position(select(QueueItem.id)).order_by(QueueItem.position, QueueItem.id).limit(limit)
    if session.get_bind().dialect.name == "postgresql":
        q = q.with_for_update(skip_locked=True)
    ids = list(session.scalars(q))
    if not ids:
        return []
    session.execute(update(QueueItem)
                    .where(QueueItem.id.in_(ids), QueueItem.state == "queued")
                    .values(state="running", position=None, started_at=utcnow(),
                            worker_id=worker_id)
                    .execution_options(synchronize_session=False))
    items = list(session.scalars(
        select(QueueItem).where(QueueItem.id.in_(ids), QueueItem.state == "running",
                                QueueItem.worker_id == worker_id)
        .execution_options(populate_existing=True)))
    return sorted(items, key=lambda it: ids.index(it.id))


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
        items_ended(session, [item])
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
                            .values(state="cancelled", position=None, finished_at=utcnow())
                            .execution_options(synchronize_session=False))
            if _ENDED:
                items_ended(session, list(session.scalars(
                    select(QueueItem).where(QueueItem.id.in_(ids))
                    .execution_options(populate_existing=True))))
        audit.record(session, actor, "clear", None, count=len(ids))
    bus.publish("queue", {"cleared": len(ids)})
    return len(ids)


def is_paused(session: Session) -> bool:
    row = session.get(KeyValue, PAUSED_KEY)
    return bool(row and row.value)


def is_paused_now(session: Session) -> bool:
    """:func:`is_paused` read from the database again (not the session's copy): what a claim
    reads once it holds the queue's lock."""
    return bool(session.scalar(select(KeyValue.value).where(KeyValue.key == PAUSED_KEY)))


def set_paused(factory: sessionmaker[Session], bus: EventBus, paused: bool, actor: str) -> None:
    """Pause (or resume) the queue. A claim reads the pause again once it holds the queue's
    lock (:func:`is_paused_now`), so a claim that waited for the lock while the pause
    committed does not start. The pause does not wait for the queue's lock itself: an e-stop
    pauses, and must not wait behind a long writer of the queue."""
    with factory.begin() as session:
        lock_table(session, KeyValue.__tablename__)  # two API processes may create it at once
        row = session.get(KeyValue, PAUSED_KEY)
        if row is None:
            session.add(KeyValue(key=PAUSED_KEY, value=paused))
        else:
            row.value = paused
        audit.record(session, actor, "pause" if paused else "resume")
    bus.publish("queue", {"paused": paused})
