"""E-STOP and reset: the rig first, then the record, so that nothing after the stop can fail it.

An e-stop is sent to the rig before anything touches the database; it is reported as done only
when the rig confirmed it within ``estop_timeout_s``. The queue is then held — in memory at once,
and in the database when it can be written — until an operator resumes it explicitly; a reset
clears the rig's e-stop but not the hold. Storage failures after the stop (a full disk, a locked
database) are reported in the answer's notes, never as a failed e-stop.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import TYPE_CHECKING

from vsl_lab.rig.base import EstopResult
from vsl_lab.services import audit, queue

if TYPE_CHECKING:
    from vsl_lab.lab import Lab

log = logging.getLogger(__name__)


def estop(lab: Lab, actor: str) -> tuple[EstopResult, list[str]]:
    """Stop the rig now; returns the rig's confirmation and notes on what could not be stored."""
    lab.worker.hold("e-stop: the queue stays paused until an operator resumes it")
    result = lab.rig.estop(lab.settings.estop_timeout_s)
    lab.worker.abort(f"e-stop by {actor}")
    log.warning("e-stop by %s: %s (%s)", actor, "confirmed" if result.confirmed
                else "NOT CONFIRMED by the rig", result.detail)
    notes: list[str] = []
    _try(notes, "pausing the queue in the database",
         lambda: queue.set_paused(lab.factory, lab.bus, True, actor))
    _try(notes, "writing the audit log", lambda: _audit(lab, actor, "estop", result))
    _try(notes, "publishing the event", lambda: lab.bus.publish(
        "rig", {"estopped": True, "confirmed": result.confirmed, "by": actor}))
    return result, notes


def reset(lab: Lab, actor: str) -> list[str]:
    """Clear the rig's e-stop; the queue stays paused until resumed."""
    lab.rig.reset()
    notes: list[str] = []
    _try(notes, "writing the audit log", lambda: _audit(lab, actor, "reset", None))
    _try(notes, "publishing the event", lambda: lab.bus.publish(
        "rig", {"estopped": False, "by": actor}))
    lab.worker.notify()
    return notes


def resume(lab: Lab, actor: str) -> None:
    """Resume the queue (and release an e-stop's hold)."""
    queue.set_paused(lab.factory, lab.bus, False, actor)
    lab.worker.release()
    lab.worker.notify()


def _audit(lab: Lab, actor: str, action: str, result: EstopResult | None) -> None:
    with lab.factory.begin() as session:
        if result is None:
            audit.record(session, actor, action)
        else:
            audit.record(session, actor, action, None, confirmed=result.confirmed,
                         detail=result.detail)


def _try(notes: list[str], what: str, action: Callable[[], object]) -> None:
    try:
        action()
    except Exception as exc:  # the stop happened; storing it is secondary
        log.exception("after the e-stop, %s failed", what)
        notes.append(f"{what} failed: {type(exc).__name__}: {exc}")
