"""Many API and worker processes on one database: worker leases, rig leases and commands.

- Every worker process has a row in ``workers`` and renews its lease with a heartbeat every
  ``heartbeat_s`` (default: each second, lease 10 s). A worker is *dead* once it stopped, once
  its lease expired, or — on its own host, in its own PID namespace — once its process is gone.
  Only a dead worker's running item is recovered as ``interrupted``
  (:func:`vsl_lab.services.worker.recover_interrupted`), so a killed worker's item is recovered
  within about a second on its host and within lease + heartbeat (≈ 11 s) from anywhere else.
- A bridged rig has exactly one worker: the holder of its row in ``rig_leases``, renewed with
  the heartbeat. A second worker for the same rig is refused while the holder is alive.
- Abort, e-stop, reset and resume reach the worker that must obey through ``commands``: any
  API process inserts a row for each worker concerned, the worker polls its pending commands
  every ``COMMAND_POLL_S`` and writes its answer (for an e-stop: whether the rig confirmed),
  which the API process waits for.

Clocks: every lease time is read from the database server's clock on PostgreSQL
(:func:`db_now`), so workers on hosts whose clocks drifted keep their leases; SQLite serves
one host, whose clock every process shares.
"""

from __future__ import annotations

import logging
import os
import socket
import time
import uuid
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from enum import StrEnum
from typing import Any

from sqlalchemy import bindparam, delete, func, or_, select, update
from sqlalchemy.orm import Session, sessionmaker

from vsl_lab.db.engine import lock_table
from vsl_lab.db.models import Command, RigLease, WorkerLease, utcnow

log = logging.getLogger(__name__)

COMMAND_POLL_S = 0.02
"""How often a worker looks for commands [s]: an abort or e-stop is obeyed well within 100 ms."""


class CommandAction(StrEnum):
    """What a command tells a worker to do (``commands.action``); a stored action is read
    back through this enum, so an unknown one is refused where it is read."""

    ABORT = "abort"
    ESTOP = "estop"
    RESET = "reset"
    RESUME = "resume"


FORGET_AFTER = timedelta(days=1)
"""Rows of workers stopped or dead for this long are deleted, with their commands."""


def _read(path: str) -> str:
    try:
        with open(path) as f:
            return f.read().strip()
    except OSError:
        return ""


def _pid_namespace() -> str:
    try:
        return os.readlink("/proc/self/ns/pid")
    except OSError:
        return ""


@dataclass(frozen=True)
class HostIdentity:
    """Where a process runs: its PIDs mean something only on the same host, boot and PID
    namespace (containers on one host have their own)."""

    host: str
    boot_id: str
    pid_namespace: str

    @classmethod
    def here(cls) -> HostIdentity:
        return cls(socket.gethostname(), _read("/proc/sys/kernel/random/boot_id"),
                   _pid_namespace())

    def as_dict(self) -> dict[str, str]:
        return {"host": self.host, "boot_id": self.boot_id, "pid_namespace": self.pid_namespace}


HERE = HostIdentity.here()


def pid_alive(pid: int) -> bool:
    """Whether process ``pid`` exists on this host (a zombie counts as gone)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    stat = _read(f"/proc/{pid}/stat")
    if stat:
        state = stat.rsplit(")", 1)[-1].split()[:1]
        if state == ["Z"]:
            return False
    return True


def db_now(session: Session) -> datetime:
    """The time every lease is written and read with: on PostgreSQL the database server's
    clock (``now()``: one clock for every host, so a drifted host keeps its lease), on SQLite
    this host's (SQLite serves one host only)."""
    if session.get_bind().dialect.name == "postgresql":
        now = session.scalar(select(func.now()))
        if isinstance(now, datetime) and now.tzinfo is not None:
            return now.astimezone(UTC)
    return utcnow()


def is_gone(worker: WorkerLease) -> bool:
    """Its process is known to be gone: it runs on this host (same boot and PID namespace)
    and its PID no longer exists."""
    ident = (worker.status or {}).get("identity") or {}
    if (ident.get("host") == HERE.host and ident.get("boot_id") == HERE.boot_id
            and ident.get("pid_namespace") == HERE.pid_namespace and HERE.boot_id):
        return not pid_alive(worker.pid)
    return False


def is_dead(worker: WorkerLease, now: datetime | None = None) -> bool:
    """Stopped, lease expired, or its process gone from this host."""
    now = now or utcnow()
    if worker.stopped_at is not None or worker.lease_expires_at <= now:
        return True
    return is_gone(worker)


def register(factory: sessionmaker[Session], rig: str, rig_mode: str, lease_s: float) -> str:
    """A new worker row; returns its id."""
    worker_id = uuid.uuid4().hex
    with factory.begin() as session:
        now = db_now(session)
        session.add(WorkerLease(id=worker_id, host=HERE.host[:255], pid=os.getpid(),
                                rig=rig[:255], rig_mode=rig_mode[:64], started_at=now,
                                heartbeat_at=now,
                                lease_expires_at=now + timedelta(seconds=lease_s),
                                status={"identity": HERE.as_dict()}))
    return worker_id


def heartbeat(factory: sessionmaker[Session], worker_id: str, lease_s: float,
              status: dict[str, Any]) -> None:
    """Renew the worker's lease and record its rig's status."""
    with factory.begin() as session:
        now = db_now(session)
        session.execute(update(WorkerLease).where(WorkerLease.id == worker_id).values(
            heartbeat_at=now, lease_expires_at=now + timedelta(seconds=lease_s),
            stopped_at=None, status={"identity": HERE.as_dict(), **status}))


def renew_for_claim(session: Session, worker_id: str, lease_s: float) -> bool:
    """Inside a claim's transaction: renew the claimer's lease, so that what it claims is not
    recovered at once because its last heartbeat is older than the lease (a worker that was
    starting, or starved, for longer than its lease). False, and nothing may be claimed, when
    the worker has no lease or it was ended (``retire``)."""
    now = db_now(session)
    done = session.execute(
        update(WorkerLease).where(WorkerLease.id == worker_id, WorkerLease.stopped_at.is_(None))
        .values(heartbeat_at=now, lease_expires_at=now + timedelta(seconds=lease_s))
        .execution_options(synchronize_session=False))
    return bool(getattr(done, "rowcount", 0))


def retire(factory: sessionmaker[Session], worker_id: str) -> None:
    """The worker stopped cleanly: end its lease and give up its rig."""
    with factory.begin() as session:
        now = db_now(session)
        session.execute(update(WorkerLease).where(WorkerLease.id == worker_id)
                        .values(stopped_at=now, lease_expires_at=now))
        session.execute(delete(RigLease).where(RigLease.worker_id == worker_id))
        session.execute(update(Command).where(Command.worker_id == worker_id,
                                              Command.state == "pending")
                        .values(state="expired", done_at=now))


def live_workers(session: Session, exclude: str | None = None) -> list[WorkerLease]:
    now = db_now(session)
    rows = session.scalars(select(WorkerLease).where(WorkerLease.stopped_at.is_(None),
                                                     WorkerLease.lease_expires_at > now)
                           .order_by(WorkerLease.started_at))
    return [w for w in rows if w.id != exclude and not is_dead(w, now)]


SILENT_FOR = timedelta(seconds=60)
"""A worker whose lease expired less than this long ago, which never retired and whose
process is not known to be gone, may be hung (SIGSTOP, swapping, a frozen VM): it still holds
its rig and goes on when it wakes, so an e-stop is sent to it too and is not confirmed
without its answer. After this long it counts as gone, unless it still holds a bridged rig's
lease (a physical rig without a live worker cannot be stopped from here either)."""


def silent_workers(session: Session, exclude: str | None = None) -> list[WorkerLease]:
    """Workers that may be hung: lease expired, never retired, process not known to be gone,
    and expired for less than ``SILENT_FOR`` or still the holder of a rig's lease."""
    now = db_now(session)
    holders = set(session.scalars(select(RigLease.worker_id)))
    rows = session.scalars(select(WorkerLease).where(WorkerLease.stopped_at.is_(None),
                                                     WorkerLease.lease_expires_at <= now)
                           .order_by(WorkerLease.started_at))
    return [w for w in rows if w.id != exclude and not is_gone(w)
            and (w.lease_expires_at > now - SILENT_FOR or w.id in holders)]


def dead_worker_ids(session: Session, ids: set[str]) -> set[str]:
    """Which of ``ids`` are dead (or unknown)."""
    if not ids:
        return set()
    now = db_now(session)
    rows = {w.id: w for w in session.scalars(select(WorkerLease)
                                             .where(WorkerLease.id.in_(ids)))}
    return {i for i in ids if i not in rows or is_dead(rows[i], now)}


def forget_old(factory: sessionmaker[Session]) -> None:
    """Delete long-dead workers and old commands (housekeeping)."""
    with factory.begin() as session:
        cutoff = db_now(session) - FORGET_AFTER
        session.execute(delete(WorkerLease).where(or_(WorkerLease.stopped_at < cutoff,
                                                      WorkerLease.lease_expires_at < cutoff)))
        session.execute(delete(Command).where(Command.at < cutoff))


class RigTaken(RuntimeError):
    """Another live worker drives this rig."""


def acquire_rig(factory: sessionmaker[Session], rig: str, worker_id: str,
                lease_s: float) -> None:
    """Take the lease on ``rig`` for ``worker_id``, or raise :class:`RigTaken`."""
    with factory.begin() as session:
        lock_table(session, RigLease.__tablename__)
        now = db_now(session)
        row = session.get(RigLease, rig)
        if row is not None and row.worker_id != worker_id:
            holder = session.get(WorkerLease, row.worker_id)
            if row.expires_at > now and holder is not None and not is_dead(holder, now):
                raise RigTaken(f"the rig {rig} is driven by worker {holder.id[:8]} on "
                               f"{holder.host} (pid {holder.pid}); a bridged rig has exactly "
                               "one worker: stop that one first")
        if row is None:
            session.add(RigLease(rig=rig, worker_id=worker_id,
                                 expires_at=now + timedelta(seconds=lease_s)))
        else:
            row.worker_id, row.expires_at = worker_id, now + timedelta(seconds=lease_s)


def renew_rig(factory: sessionmaker[Session], rig: str, worker_id: str, lease_s: float) -> bool:
    """Extend our lease on ``rig``; False if we no longer hold it."""
    with factory.begin() as session:
        now = db_now(session)
        result = session.execute(update(RigLease).where(RigLease.rig == rig,
                                                        RigLease.worker_id == worker_id)
                                 .values(expires_at=now + timedelta(seconds=lease_s)))
        return int(getattr(result, "rowcount", 0) or 0) == 1


def rig_holders(session: Session) -> dict[str, str]:
    """Each bridged rig's lease holder (worker id), by rig."""
    return {r.rig: r.worker_id for r in session.scalars(select(RigLease))}


def holds_rig(session: Session, rig: str, worker_id: str) -> bool:
    row = session.get(RigLease, rig)
    return row is not None and row.worker_id == worker_id and row.expires_at > db_now(session)


# commands -------------------------------------------------------------------------------------

def send(factory: sessionmaker[Session], action: CommandAction, worker_ids: list[str],
         actor: str, item_id: int | None = None, reason: str | None = None) -> list[int]:
    """One pending command per worker; returns their ids."""
    action = CommandAction(action)  # a ValueError for anything else
    if not worker_ids:
        return []
    with factory.begin() as session:
        rows = [Command(action=action.value, worker_id=w, item_id=item_id, actor=actor[:64],
                        reason=reason, state="pending", result={}) for w in worker_ids]
        session.add_all(rows)
        session.flush()
        return [r.id for r in rows]


_ANY_PENDING = select(Command.id).where(Command.worker_id == bindparam("worker_id"),
                                        Command.state == "pending").limit(1)
"""Built once: :func:`any_pending` runs it 50 times a second in every worker."""


def any_pending(factory: sessionmaker[Session], worker_id: str) -> bool:
    """Whether ``worker_id`` has a command it has not answered: the control thread's poll,
    every ``COMMAND_POLL_S``. One prepared statement on a pooled connection, not a query built
    for an ORM session: 0.08 ms of CPU instead of 0.33 ms, so that an idle worker no longer
    spends about 7 % of a core on asking (issue 22). What it finds, :func:`pending` loads."""
    engine = factory.kw.get("bind")
    if engine is None:  # a factory that binds per table (binds=): the ORM finds the engine
        with factory() as session:
            return bool(pending(session, worker_id))
    with engine.connect() as conn:
        return conn.execute(_ANY_PENDING, {"worker_id": worker_id}).first() is not None


def pending(session: Session, worker_id: str) -> list[Command]:
    return list(session.scalars(select(Command).where(Command.worker_id == worker_id,
                                                      Command.state == "pending")
                                .order_by(Command.id)))


def has_pending(session: Session, worker_id: str, action: CommandAction) -> bool:
    """Whether ``worker_id`` has an ``action`` command it has not answered yet."""
    return session.scalar(select(Command.id).where(
        Command.worker_id == worker_id, Command.state == "pending",
        Command.action == action.value).limit(1)) is not None


def complete(factory: sessionmaker[Session], command_id: int, result: dict[str, Any]) -> None:
    with factory.begin() as session:
        session.execute(update(Command).where(Command.id == command_id)
                        .values(state="done", done_at=utcnow(), result=result))


def wait(factory: sessionmaker[Session], command_ids: list[int],
         timeout_s: float) -> dict[int, dict[str, Any] | None]:
    """Each command's result once its worker answered; None for those still pending at the
    deadline."""
    deadline = time.monotonic() + timeout_s
    results: dict[int, dict[str, Any] | None] = dict.fromkeys(command_ids)
    todo = set(command_ids)
    while todo:
        with factory() as session:
            for c in session.scalars(select(Command).where(Command.id.in_(todo),
                                                           Command.state == "done")):
                results[c.id] = dict(c.result or {})
                todo.discard(c.id)
        if not todo or time.monotonic() >= deadline:
            break
        time.sleep(0.005)
    return results
