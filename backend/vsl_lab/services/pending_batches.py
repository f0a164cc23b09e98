"""Batches too large to check inside their request: accepted at once (202), checked in a
background thread of the API process, then queued — all in one transaction — or refused.

A batch stays all-or-nothing, as a batch checked in its request (``queue.submit``): its items
are queued only once every one of them passed, in the same transaction that marks the batch
``queued``; if any is refused, none is queued and the batch lists each refused item with its
index, field path and message (every refused item, not only the first). The checks' progress
(``checked`` of ``total``) is written to the database as it goes, so any API process can show
it. A process that dies while checking leaves its batch ``checking`` with nothing queued; the
next process on the same host to start (or a housekeeping round) marks it ``failed``.
"""

from __future__ import annotations

import logging
import os
import socket
import threading
import uuid
from collections.abc import Callable
from concurrent.futures import Executor
from dataclasses import dataclass, field

from sqlalchemy import select
from sqlalchemy.orm import Session, sessionmaker

from vsl_lab.db.models import PendingBatch, QueueItem, utcnow
from vsl_lab.errors import NotFound
from vsl_lab.rig.base import RigLimits
from vsl_lab.services import queue
from vsl_lab.services.events import EventBus
from vsl_lab.services.validation import NOMINAL, ActiveModel, RunBounds, batch_errors
from vsl_lab.specs import ImpactSpec, MotionSpec

log = logging.getLogger(__name__)
PROGRESS_EVERY = 16
"""Write the progress at most once per this many newly checked items (and at the end)."""


def _checker() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


@dataclass(frozen=True)
class BatchChecks:
    """What the background checks need, built once by the lab and passed in."""

    factory: sessionmaker[Session]
    bus: EventBus
    limits: RigLimits
    hic_max: float
    bounds: RunBounds
    executor: Callable[[], Executor | None]
    """The pool the interlock's predictions run on (created on first use; None: this thread)."""
    notify: Callable[[], None] = lambda: None
    """Told when items were queued (the local worker's wake-up)."""
    models: Callable[[], ActiveModel] = lambda: NOMINAL
    """The lab's active calibration (``Lab.models``), read when a batch's checks start."""
    stopping: threading.Event = field(default_factory=threading.Event)
    """Set by ``stop``: a batch still checking ends ``failed``, nothing of it queued."""
    threads: list[threading.Thread] = field(default_factory=list)


class _Stopped(Exception):
    """The process is shutting down while a batch is being checked."""


def stop(checks: BatchChecks, timeout_s: float = 10.0) -> None:
    """End the batch checks of this process: each still running ends ``failed`` (nothing of
    it queued) and its thread is joined, before the lab closes its database."""
    checks.stopping.set()
    for thread in list(checks.threads):
        thread.join(timeout_s)


def start(checks: BatchChecks, specs: list[MotionSpec | ImpactSpec], actor: str) -> str:
    """Record a pending batch of ``specs``, start checking it in a thread; returns its id."""
    batch_id = str(uuid.uuid4())
    with checks.factory.begin() as session:
        session.add(PendingBatch(id=batch_id, state="checking", total=len(specs), checked=0,
                                 refused=[], item_ids=[], submitted_by=actor,
                                 checker=_checker()))
    thread = threading.Thread(target=run, args=(checks, batch_id, specs, actor), daemon=True,
                              name=f"vsl-lab-batch-{batch_id[:8]}")
    checks.threads[:] = [t for t in checks.threads if t.is_alive()] + [thread]
    thread.start()
    return batch_id


def run(checks: BatchChecks, batch_id: str, specs: list[MotionSpec | ImpactSpec],
        actor: str) -> None:
    """Check every item of the batch, then queue them all or refuse the batch."""
    try:
        errors = batch_errors(specs, checks.limits, checks.hic_max, checks.bounds,
                              model=checks.models(), executor=checks.executor(),
                              progress=_progress_writer(checks, batch_id))
        refused = [{"index": i, "path": e[0]["path"], "message": e[0]["message"]}
                   for i, e in enumerate(errors) if e]
        if checks.stopping.is_set():
            raise _Stopped
        if refused:
            _finish(checks.factory, batch_id, "refused", refused=refused)
        else:
            def mark(session: Session, items: list[QueueItem]) -> None:
                _mark(session, batch_id, "queued", item_ids=[it.id for it in items])

            queue.append(checks.factory, checks.bus, specs, actor, batch_id, also=mark)
            checks.notify()
    except Exception as exc:  # a full disk, a dead pool, a shutdown: nothing was queued
        stopped = isinstance(exc, _Stopped) or checks.stopping.is_set()
        if not stopped:
            log.exception("checking batch %s failed", batch_id)
        error = ("the server stopped while checking this batch; nothing was queued: resubmit it"
                 if stopped else
                 f"the checks did not finish ({exc}); nothing was queued: resubmit")
        try:
            _finish(checks.factory, batch_id, "failed", error=error)
        except Exception:
            log.exception("could not record batch %s as failed", batch_id)
    try:
        checks.bus.publish("batch", {"batch_id": batch_id})
    except Exception:  # the batch's row tells its end; the event only wakes the watchers
        log.warning("could not publish the end of batch %s", batch_id, exc_info=True)


def _progress_writer(checks: BatchChecks, batch_id: str) -> Callable[[int], None]:
    factory, last = checks.factory, [0]

    def write(n: int) -> None:
        if checks.stopping.is_set():
            raise _Stopped
        if n - last[0] < PROGRESS_EVERY and n < _total(factory, batch_id):
            return
        last[0] = n
        with factory.begin() as session:
            row = session.get(PendingBatch, batch_id)
            if row is not None and row.state == "checking":
                row.checked = n
    return write


def _total(factory: sessionmaker[Session], batch_id: str) -> int:
    with factory() as session:
        row = session.get(PendingBatch, batch_id)
        return row.total if row is not None else 0


def _mark(session: Session, batch_id: str, state: str, **values: object) -> None:
    row = session.get(PendingBatch, batch_id)
    if row is None:
        return
    row.state, row.finished_at = state, utcnow()
    if state != "failed":
        row.checked = row.total
    for name, value in values.items():
        setattr(row, name, value)


def _finish(factory: sessionmaker[Session], batch_id: str, state: str,
            **values: object) -> None:
    with factory.begin() as session:
        _mark(session, batch_id, state, **values)


def get(session: Session, batch_id: str) -> PendingBatch:
    row = session.get(PendingBatch, batch_id)
    if row is None:
        raise NotFound(f"no pending batch with id {batch_id!r}")
    return row


def fail_orphans(factory: sessionmaker[Session]) -> int:
    """Mark ``failed`` the batches left ``checking`` by a process of this host that is gone
    (nothing of theirs was queued); returns how many."""
    host = socket.gethostname()
    n = 0
    with factory.begin() as session:
        for row in session.scalars(select(PendingBatch).where(PendingBatch.state == "checking")):
            name, _, pid = row.checker.rpartition(":")
            if name == host and pid.isdigit() and not _alive(int(pid)):
                _mark(session, row.id, "failed", error=(
                    "the server stopped while checking this batch; nothing was queued: "
                    "resubmit it"))
                n += 1
    return n


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True
