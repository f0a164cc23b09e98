"""What a worker does with a command another process sent it through the database (e-stop,
abort, reset, resume; ``leases.CommandAction``): :func:`obey`."""

from __future__ import annotations

import logging
from typing import Any, Protocol

from vsl_lab.db.models import Command
from vsl_lab.rig.base import Rig
from vsl_lab.services.leases import CommandAction

log = logging.getLogger("vsl_lab.services.worker")


class Obeys(Protocol):
    """The side of a worker that commands act on."""

    rig: Rig
    estop_timeout_s: float

    def hold(self, reason: str) -> None: ...

    def release(self) -> None: ...

    def notify(self) -> None: ...

    def abort(self, reason: str = "aborted", item_id: int | None = None) -> bool: ...


def obey(worker: Obeys, cmd: Command) -> dict[str, Any]:
    """Carry out ``cmd`` on ``worker``; the answer the sender reads (``leases.complete``)."""
    who = cmd.actor
    try:
        action = CommandAction(cmd.action)
    except ValueError:
        return {"detail": f"unknown command {cmd.action!r}"}
    if action is CommandAction.ESTOP:
        worker.hold("e-stop: the queue stays paused until an operator resumes it")
        worker.abort(f"e-stop by {who}")  # a flag: the rig is told at once, next line
        result = worker.rig.estop(worker.estop_timeout_s)
        log.warning("e-stop by %s (via the database): %s (%s)", who,
                    "confirmed" if result.confirmed else "NOT CONFIRMED by the rig",
                    result.detail)
        return {"confirmed": result.confirmed, "detail": result.detail}
    if action is CommandAction.ABORT:
        if worker.abort(cmd.reason or f"aborted by {who}", cmd.item_id):
            return {"aborted": True}
        return {"aborted": False, "detail": f"item {cmd.item_id} is not running here"}
    if action is CommandAction.RESET:
        try:
            worker.rig.reset()
        except Exception as exc:
            return {"reset": False, "detail": f"{type(exc).__name__}: {exc}"}
        worker.notify()
        return {"reset": True}
    if action is CommandAction.RESUME:
        worker.release()
        worker.notify()
        return {"resumed": True}
    return {"detail": f"unknown command {cmd.action!r}"}
