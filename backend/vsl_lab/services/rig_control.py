"""E-STOP and reset: the rig first, then the record, so that nothing after the stop can fail it.

An e-stop is sent to this process's rig before anything touches the database, and to every
other live worker through the database; it is reported as done only when every rig confirmed
it within ``estop_timeout_s`` (a worker elsewhere: its answer recorded in the database within
``estop_timeout_s + fleet.ROUND_TRIP_S``). The queue is held — in memory at once, and in the
database before any other worker is told (``estop_barrier``: no worker claims an item while
the e-stop is in flight, not even one that starts meanwhile) — until an operator resumes it
explicitly; a reset clears the rig's e-stop but not the hold. Storage failures after the stop
(a full disk, a locked database) are reported in the answer's notes, never as a failed
e-stop.
"""

from __future__ import annotations

import logging
import threading
import time
import uuid
from collections.abc import Callable
from typing import TYPE_CHECKING, Protocol

from vsl_lab.rig.base import EstopResult
from vsl_lab.services import audit, estop_barrier, fleet, leases, queue
from vsl_lab.services.leases import CommandAction

if TYPE_CHECKING:
    from sqlalchemy.orm import Session, sessionmaker

    from vsl_lab.rig.base import Rig
    from vsl_lab.services.events import EventBus
    from vsl_lab.services.worker import Worker
    from vsl_lab.settings import Settings

log = logging.getLogger(__name__)


class Lab(Protocol):
    """What the e-stop, reset, resume and abort use of the running lab (``vsl_lab.lab.Lab``
    is one): its database, bus, rig, worker (None in an ``api`` process) and settings."""

    @property
    def factory(self) -> sessionmaker[Session]: ...

    @property
    def bus(self) -> EventBus: ...

    @property
    def rig(self) -> Rig: ...

    @property
    def worker(self) -> Worker | None: ...

    @property
    def settings(self) -> Settings: ...


def estop(lab: Lab, actor: str) -> tuple[EstopResult, list[str]]:
    """Stop every rig now; returns whether each confirmed, and notes on what was not stored.

    This process's own rig (``serve``, or a worker-less ``api`` has none) is stopped first,
    before anything touches the database. Every other live worker gets the e-stop through the
    database and answers there; the answer is confirmed only when every rig confirmed.
    """
    results: list[tuple[str, EstopResult]] = []
    token = uuid.uuid4().hex
    worker = lab.worker
    if worker is not None:
        worker.hold("e-stop: the queue stays paused until an operator resumes it")
        worker.abort(f"e-stop by {actor}")  # a flag: the rig is told at once, next line
        local = lab.rig.estop(lab.settings.estop_timeout_s)
        results.append(("this server's rig", local))
    notes: list[str] = []
    try:
        results += fleet.estop_workers(lab.factory, actor, lab.settings.estop_timeout_s,
                                       exclude=worker.worker_id if worker else None,
                                       token=token)
    except Exception as exc:
        log.exception("the e-stop could not reach the other workers")
        if worker is None:  # the database is the only way to the rigs
            results.append(("the workers", EstopResult(
                False, f"the e-stop could not reach the workers through the database: "
                       f"{type(exc).__name__}: {exc}")))
        else:
            notes.append(f"reaching other workers failed: {type(exc).__name__}: {exc}")
    result = fleet.combine(results)
    log.warning("e-stop by %s: %s (%s)", actor, "confirmed" if result.confirmed
                else "NOT CONFIRMED by the rig", result.detail)
    _record_estop(lab, actor, token, result, notes)
    return result, notes


RECORD_WAIT_S = 0.5
"""How long an e-stop's answer waits for its record (the queue's pause, the audit log, the
event) when the database is slow or locked [s]; the record is written anyway, later."""


def _record_estop(lab: Lab, actor: str, token: str, result: EstopResult,
                  notes: list[str]) -> None:
    """Pause the queue in the database again and end the e-stop's in-flight marker
    (``estop_barrier.estop_answered``; retried for ``fleet.DELIVERY_RETRY_S`` while the
    database refuses it: the workers that got no e-stop must not start the next item once it
    is free), then the audit log and the event — on a thread of its own, waited for at most
    ``RECORD_WAIT_S``, so that a locked database does not hold back the e-stop's answer."""
    done = threading.Event()
    own: list[str] = []

    def run() -> None:
        def pause() -> None:
            estop_barrier.estop_answered(lab.factory, lab.bus, actor, token)

        try:
            give_up = time.monotonic() + fleet.DELIVERY_RETRY_S
            paused = _try(own, "pausing the queue in the database", pause)
            while not paused and time.monotonic() < give_up:
                time.sleep(0.1)
                try:
                    pause()
                    paused = True
                    log.warning("after the e-stop by %s, the queue was paused in the "
                                "database late", actor)
                except Exception:  # logged once, above
                    pass
            _try(own, "writing the audit log", lambda: _audit(lab, actor, "estop", result))
            _try(own, "publishing the event", lambda: lab.bus.publish(
                "rig", {"estopped": True, "confirmed": result.confirmed, "by": actor}))
        finally:
            done.set()

    threading.Thread(target=run, name="vsl-lab-estop-record", daemon=True).start()
    if done.wait(RECORD_WAIT_S):
        notes.extend(own)
    else:
        notes.append(f"the database did not take the e-stop's record within {RECORD_WAIT_S:g} "
                     f"s ({'; '.join(own[:1]) or 'locked or slow?'}): pausing the queue, the "
                     "audit log and the event follow as soon as it does")


RESET_WAIT_S = 5.0
"""How long a reset waits for the other workers' answers [s]."""


def reset(lab: Lab, actor: str) -> list[str]:
    """Clear the rigs' e-stop; the queue stays paused until resumed."""
    notes: list[str] = []
    worker = lab.worker
    if worker is not None:
        lab.rig.reset()
    _try(notes, "resetting the other workers' rigs", lambda: notes.extend(fleet.broadcast(
        lab.factory, CommandAction.RESET, actor, exclude=worker.worker_id if worker else None,
        wait_s=RESET_WAIT_S)))
    _try(notes, "writing the audit log", lambda: _audit(lab, actor, "reset", None))
    _try(notes, "publishing the event", lambda: lab.bus.publish(
        "rig", {"estopped": False, "by": actor}))
    if worker is not None:
        worker.notify()
    return notes


def resume(lab: Lab, actor: str) -> None:
    """Resume the queue (and release every worker's e-stop hold)."""
    queue.set_paused(lab.factory, lab.bus, False, actor)
    worker = lab.worker
    if worker is not None:
        worker.release()
        worker.notify()
    fleet.broadcast(lab.factory, CommandAction.RESUME, actor,
                    exclude=worker.worker_id if worker else None)


def held(lab: Lab) -> str | None:
    """Why the queue is held after an e-stop (this process's worker, or any live one)."""
    if lab.worker is not None and lab.worker.held:
        return lab.worker.held
    try:
        with lab.factory() as session:
            for w in leases.live_workers(session):
                reason = (w.status or {}).get("held")
                if reason:
                    return str(reason)
    except Exception:
        log.exception("could not read the workers' holds")
    return None


def abort(lab: Lab, actor: str, wait_s: float = 1.0) -> list[int]:
    """Stop every running item with a jerk-limited stop (its own worker does, wherever it
    runs); returns their ids (empty: nothing runs). Waits up to ``wait_s`` for the other
    workers to acknowledge (:func:`abort_with_notes` also says who did not)."""
    return abort_with_notes(lab, actor, wait_s)[0]


def abort_with_notes(lab: Lab, actor: str, wait_s: float = 1.0) -> tuple[list[int], list[str]]:
    """:func:`abort`, and a note for each item whose worker did not acknowledge within
    ``wait_s`` (hung, say: it obeys when it wakes, so the operator should use the e-stop)."""
    reason = f"aborted by {actor}"
    with lab.factory() as session:
        items = [(it.id, it.worker_id) for it in queue.running(session)]
    worker = lab.worker
    ids: list[int] = []
    sent: dict[int, tuple[int, str]] = {}
    for item_id, worker_id in items:
        ids.append(item_id)
        if worker is not None and worker.current_item_id == item_id:
            worker.abort(reason)
        elif worker_id is not None:
            (cid,) = leases.send(lab.factory, CommandAction.ABORT, [worker_id], actor,
                                 item_id=item_id, reason=reason)
            sent[cid] = (item_id, worker_id)
    if worker is not None and not items and worker.current_item_id is not None:
        ids.append(worker.current_item_id)  # claimed a moment ago
        worker.abort(reason)
    notes: list[str] = []
    if sent:
        answers = leases.wait(lab.factory, list(sent), wait_s)
        for cid, (item_id, worker_id) in sent.items():
            if answers[cid] is None:
                notes.append(f"item {item_id}: its worker {worker_id[:8]} did not acknowledge "
                             f"the abort within {wait_s:g} s (hung?); it stops the item when "
                             "it answers again — use the e-stop if the rig must stop now")
    return ids, notes


def _audit(lab: Lab, actor: str, action: str, result: EstopResult | None) -> None:
    with lab.factory.begin() as session:
        if result is None:
            audit.record(session, actor, action)
        else:
            audit.record(session, actor, action, None, confirmed=result.confirmed,
                         detail=result.detail)


def _try(notes: list[str], what: str, action: Callable[[], object]) -> bool:
    try:
        action()
    except Exception as exc:  # the stop happened; storing it is secondary
        log.exception("after the e-stop, %s failed", what)
        notes.append(f"{what} failed: {type(exc).__name__}: {exc}")
        return False
    return True
