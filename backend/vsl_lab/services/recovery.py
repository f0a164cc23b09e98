"""Recovery of the items of dead workers: marked ``interrupted``, their samples kept."""

from __future__ import annotations

import logging

from sqlalchemy import select, update
from sqlalchemy.orm import Session, sessionmaker

from vsl_lab.db.engine import lock_table
from vsl_lab.db.models import QueueItem, Run, utcnow
from vsl_lab.db.states import FINISHED_STATES
from vsl_lab.services import leases, queue
from vsl_lab.services.events import EventBus

log = logging.getLogger(__name__)


def recover_interrupted(factory: sessionmaker[Session], exclude: str | None = None,
                        bus: EventBus | None = None) -> int:
    """Mark ``interrupted`` the running items (and their runs) of dead workers — stopped,
    lease expired, or process gone from this host (``leases.is_dead``) — never those of a
    live worker, nor of ``exclude`` (the caller's own). Their samples stay."""
    with factory() as session:  # a read first: no write lock when nothing is running
        owners = set(session.scalars(select(QueueItem.worker_id)
                                     .where(QueueItem.state == "running")))
        stuck = session.scalar(select(Run.id).join(QueueItem, QueueItem.run_id == Run.id)
                               .where(Run.status == "running",
                                      QueueItem.state.in_(FINISHED_STATES)).limit(1))
    if not owners and stuck is None:
        return 0
    with factory.begin() as session:
        lock_table(session, QueueItem.__tablename__)
        items = list(session.scalars(select(QueueItem).where(QueueItem.state == "running")))
        dead = leases.dead_worker_ids(session, {it.worker_id for it in items
                                                if it.worker_id and it.worker_id != exclude})
        recovered = [it for it in items
                     if it.worker_id is None or it.worker_id in dead]
        now = utcnow()
        for item in recovered:
            item.state, item.finished_at = "interrupted", now
            item.error = ("the worker stopped while this ran (its lease expired or its "
                          "process ended); samples up to then are kept")
            if item.run_id is not None:
                run = session.get(Run, item.run_id)
                if run is not None and run.status == "running":
                    run.status, run.error, run.finished_at = "interrupted", item.error, now
        queue.items_ended(session, recovered)
        # runs left running by an item that ended anyway
        finished_runs = select(QueueItem.run_id).where(QueueItem.state.in_(FINISHED_STATES),
                                                       QueueItem.run_id.is_not(None))
        session.execute(update(Run).where(Run.status == "running", Run.id.in_(finished_runs))
                        .values(status="interrupted", finished_at=now)
                        .execution_options(synchronize_session=False))
        events = [queue.item_event(it) for it in recovered]
    if events:
        bus = bus or EventBus(factory)
        for ev in events:
            try:
                bus.publish("item", ev)
            except Exception:
                log.exception("could not publish the recovery of item %s", ev["item_id"])
    return len(recovered)
