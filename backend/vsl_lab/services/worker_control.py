"""A worker's control thread: every ``leases.COMMAND_POLL_S`` it carries out the commands
other processes sent the worker through the database (``worker_commands``), and every
``heartbeat_s`` it renews the worker's lease (with an exclusive rig, the rig's too) and stops
the items another process has recovered meanwhile."""

from __future__ import annotations

import logging
import threading
import time
from typing import Any, Protocol

from sqlalchemy import select
from sqlalchemy.orm import Session, sessionmaker

from vsl_lab.db.models import QueueItem
from vsl_lab.services import leases
from vsl_lab.services.claims import Claim
from vsl_lab.services.worker_commands import Obeys, obey

log = logging.getLogger("vsl_lab.services.worker")


class Controlled(Obeys, Protocol):
    """The side of a worker its control thread reads and acts on."""

    factory: sessionmaker[Session]
    worker_id: str | None
    lease_s: float
    heartbeat_s: float
    exclusive_rig: bool
    rig_name: str

    @property
    def claims(self) -> list[Claim]: ...

    def status(self) -> dict[str, Any]: ...

    def lose_rig(self) -> None: ...


def control_loop(worker: Controlled, stop: threading.Event) -> None:
    """Obey commands and beat the heart until ``stop`` is set; a database that cannot be
    reached is logged once and tried again (the lease tells the others)."""
    next_beat = 0.0
    failing = False
    while not stop.is_set():
        try:
            obey_commands(worker)
            if time.monotonic() >= next_beat:
                next_beat = time.monotonic() + worker.heartbeat_s
                heartbeat(worker)
            failing = False
        except Exception:  # a locked or full database: keep going, the lease tells
            if not failing:
                log.exception("the worker's control thread could not reach the database")
            failing = True
        stop.wait(leases.COMMAND_POLL_S)


def heartbeat(worker: Controlled) -> None:
    """Renew the worker's lease (and the rig's); abort what this worker no longer holds."""
    assert worker.worker_id is not None
    leases.heartbeat(worker.factory, worker.worker_id, worker.lease_s, worker.status())
    if worker.exclusive_rig and not leases.renew_rig(worker.factory, worker.rig_name,
                                                     worker.worker_id, worker.lease_s):
        worker.lose_rig()
    ids = [c.item_id for c in worker.claims]
    if ids:
        with worker.factory() as session:
            ours = set(session.scalars(select(QueueItem.id).where(
                QueueItem.id.in_(ids), QueueItem.state == "running",
                QueueItem.worker_id == worker.worker_id)))
        for item_id in ids:
            if item_id not in ours and worker.abort(
                    "aborted: the item was recovered by another process", item_id):
                log.error("item %s was recovered by another process (this worker's lease "
                          "had expired); stopping it", item_id)


def obey_commands(worker: Controlled) -> None:
    """Carry out the commands other processes sent ``worker``, each answered after a
    heartbeat, so that whoever sees the answer also sees its effect (an e-stop, say)."""
    assert worker.worker_id is not None
    if not leases.any_pending(worker.factory, worker.worker_id):
        return
    with worker.factory() as session:
        commands = leases.pending(session, worker.worker_id)
    for cmd in commands:
        result = obey(worker, cmd)
        leases.heartbeat(worker.factory, worker.worker_id, worker.lease_s, worker.status())
        leases.complete(worker.factory, cmd.id, result)
