"""The workers' rigs as seen from an API process: status from the workers' heartbeats, and
e-stop, reset, resume and abort sent to them through the database (``leases.send``), with
their answers awaited there; and the processes' PostgreSQL connections against the server's
``max_connections``."""

from __future__ import annotations

import logging
import threading
import time
import uuid
from collections.abc import Callable
from typing import Any

from sqlalchemy import Engine, text
from sqlalchemy.exc import OperationalError
from sqlalchemy.orm import Session, sessionmaker

from vsl_lab.db.engine import PG_APPLICATION, PG_MAX_OVERFLOW, PG_POOL_SIZE
from vsl_lab.db.models import WorkerLease
from vsl_lab.rig.base import EstopResult, Rig, RigLimits, RigStatus, RunOutcome, RunSink, SpeedLimit
from vsl_lab.services import estop_barrier, leases
from vsl_lab.services.leases import CommandAction
from vsl_lab.specs import ImpactSpec, MotionSpec

log = logging.getLogger(__name__)
ROUND_TRIP_S = 0.25
"""Added to the rig's own time limit for the command's trip through the database [s]."""


def _who(w: WorkerLease) -> str:
    return f"worker {w.id[:8]} ({w.rig_mode} on {w.host}, pid {w.pid})"


DELIVERY_RETRY_S = 60.0
"""How long an e-stop that could not be written to the database (locked, unreachable) is
retried in the background after its answer said it was not confirmed [s]."""


def _deliver_estop(factory: sessionmaker[Session], actor: str, exclude: str | None,
                   token: str, in_flight_s: float
                   ) -> tuple[list[WorkerLease], set[str], dict[str, str], list[int]]:
    """Pause the queue and mark the e-stop in flight (committed first: a worker that
    registers or claims from then on sees it, ``estop_barrier``), then read the workers to
    stop (live and maybe hung), the hung ones' ids and the rigs' lease holders, and write
    their e-stop commands. A pause the database refuses (a full disk, say) does not hold
    back the commands: the caller writes it again after the answer."""
    try:
        with factory.begin() as session:
            estop_barrier.pause_for_estop(session, actor, token, in_flight_s)
    except Exception:
        log.exception("the e-stop by %s could not pause the queue before telling the "
                      "workers; it goes on", actor)
    with factory() as session:
        workers = leases.live_workers(session, exclude=exclude)
        hung = leases.silent_workers(session, exclude=exclude)
        rigs = leases.rig_holders(session)
    workers += hung
    ids = (leases.send(factory, CommandAction.ESTOP, [w.id for w in workers], actor)
           if workers else [])
    return workers, {w.id for w in hung}, rigs, ids


def _deliver_in_background(factory: sessionmaker[Session], actor: str, exclude: str | None,
                           token: str, in_flight_s: float
                           ) -> tuple[threading.Event, dict[str, Any]]:
    """:func:`_deliver_estop` on a thread of its own, retried for ``DELIVERY_RETRY_S`` while
    the database refuses it (a late e-stop still stops the rigs and holds the queue)."""
    done = threading.Event()
    box: dict[str, Any] = {}
    """``delivery`` once written; ``error``: the first attempt's; ``late``: set by the
    caller once it answered without waiting any longer."""

    def run() -> None:
        give_up = time.monotonic() + DELIVERY_RETRY_S
        while True:
            try:
                box["delivery"] = _deliver_estop(factory, actor, exclude, token, in_flight_s)
                if box.get("late"):
                    log.warning("the e-stop by %s was written to the database late", actor)
                return
            except Exception as exc:
                box.setdefault("error", exc)
                if time.monotonic() >= give_up:
                    log.exception("the e-stop by %s could not be written to the database",
                                  actor)
                    return
            finally:
                done.set()  # the first attempt ended: the caller decides
            time.sleep(0.1)

    threading.Thread(target=run, name="vsl-lab-estop-delivery", daemon=True).start()
    return done, box


def estop_workers(factory: sessionmaker[Session], actor: str, timeout_s: float,
                  exclude: str | None = None, token: str = "") -> list[tuple[str, EstopResult]]:
    """E-stop every live worker's rig (but ``exclude``'s), and that of every worker that may
    be hung (``leases.silent_workers``: its lease expired, but it never retired and its
    process is not known to be gone, so it still holds its rig and obeys the e-stop first
    when it wakes); each answer says whether that rig confirmed within ``timeout_s`` — no
    answer within ``timeout_s + ROUND_TRIP_S`` of the call is unconfirmed.

    The whole trip is bounded by that time: when the commands cannot even be written in
    time (SQLite's file locked by a long write, PostgreSQL slow to answer), the e-stop is
    not confirmed at once, and written in the background as soon as the database lets it.
    Raises the database's error when it refused the commands outright.

    Before any worker is read or told, the queue is paused and the e-stop ``token`` marked
    in flight until its answer's deadline (``estop_barrier``), so that no worker claims an
    item meanwhile; the caller ends the marker with ``estop_barrier.estop_answered``.
    """
    deadline = time.monotonic() + timeout_s + ROUND_TRIP_S
    written, box = _deliver_in_background(factory, actor, exclude, token or uuid.uuid4().hex,
                                          timeout_s + ROUND_TRIP_S)
    written.wait(max(0.0, deadline - time.monotonic()))
    if "delivery" not in box:
        if "error" in box and not isinstance(box["error"], OperationalError):
            raise box["error"]
        box["late"] = True
        why = (f": {type(box['error']).__name__}: {box['error']}" if "error" in box
               else " (is it locked by a long write, or unreachable?)")
        return [("the workers", EstopResult(
            False, f"the e-stop could not be written to the database within "
                   f"{timeout_s + ROUND_TRIP_S:g} s{why}; it goes to the workers as soon as "
                   "the database takes it"))]
    workers, silent, rigs, ids = box["delivery"]
    targets = {w.id for w in workers}
    # a bridged rig whose worker is gone (killed, crashed) has nobody to stop it or to confirm
    orphans = [(f"the rig {rig}", EstopResult(
        False, f"the rig {rig} has no live worker (its worker {holder[:8]} is gone), so "
               "nobody can tell it to stop or confirm that it did; start its worker again "
               "(a worker stopped cleanly gives the rig up)"))
        for rig, holder in sorted(rigs.items()) if holder not in targets and holder != exclude]
    if not workers:
        return orphans
    # a worker whose bridged rig another worker took over drives nothing: it gets the e-stop
    # too, but the rig's confirmation is its holder's
    former = {w.id: rigs[w.rig] for w in workers if rigs.get(w.rig, w.id) != w.id}
    answers = leases.wait(factory, [c for w, c in zip(workers, ids, strict=True)
                                    if w.id not in former],
                          max(0.0, deadline - time.monotonic()))
    out = []
    for w, cid in zip(workers, ids, strict=True):
        a = answers.get(cid)
        if w.id in former:
            out.append((_who(w), EstopResult(True, f"{_who(w)} no longer drives {w.rig} "
                                                   f"(worker {former[w.id][:8]} took it over); "
                                                   "sent the e-stop anyway")))
        elif a is None:
            why = (f"{_who(w)} has not renewed its lease since {w.heartbeat_at:%H:%M:%S} UTC "
                   "(hung, or gone from another host) and " if w.id in silent else
                   f"{_who(w)} ")
            out.append((_who(w), EstopResult(False, f"{why}did not answer within "
                                                    f"{timeout_s + ROUND_TRIP_S:g} s")))
        else:
            out.append((_who(w), EstopResult(bool(a.get("confirmed")),
                                             str(a.get("detail", "")))))
    return out + orphans


def broadcast(factory: sessionmaker[Session], action: CommandAction, actor: str,
              exclude: str | None = None, wait_s: float = 0.0) -> list[str]:
    """Send ``action`` (reset, resume) to every live worker; notes on those that did not
    answer within ``wait_s`` (no waiting when 0) or answered with a failure."""
    with factory() as session:
        workers = leases.live_workers(session, exclude=exclude)
    ids = leases.send(factory, action, [w.id for w in workers], actor)
    if not wait_s or not ids:
        return []
    answers = leases.wait(factory, ids, wait_s)
    notes = []
    for w, cid in zip(workers, ids, strict=True):
        a = answers[cid]
        if a is None:
            notes.append(f"{_who(w)} did not answer the {action} within {wait_s:g} s")
        elif a.get(action) is False:
            notes.append(f"{_who(w)}: {action} failed: {a.get('detail', '')}")
    return notes


def combine(results: list[tuple[str, EstopResult]]) -> EstopResult:
    """Confirmed only when there was a rig to stop and every one confirmed."""
    if not results:
        return EstopResult(False, "no worker is running, so no rig could confirm the stop")
    if len(results) == 1:
        return results[0][1]
    return EstopResult(all(r.confirmed for _, r in results),
                       "; ".join(f"{who}: {r.detail}" for who, r in results))


class FleetRig(Rig):
    """The rig of an API process without a worker: what the live workers report."""

    def __init__(self, factory: sessionmaker[Session], limits: RigLimits,
                 mode: str = "workers") -> None:
        self.factory = factory
        self.limits = limits
        self.mode = mode

    def workers(self) -> list[WorkerLease]:
        with self.factory() as session:
            return leases.live_workers(session)

    def status(self) -> RigStatus:
        workers = self.workers()
        if not workers:
            return RigStatus(mode=self.mode, connected=False, busy=False, estopped=False,
                             detail="no worker is running: start one with 'vsl-lab worker'")
        rigs: list[dict[str, Any]] = [dict((w.status or {}).get("rig") or {}) for w in workers]
        first = rigs[0]
        modes = sorted({str(r.get("mode", w.rig_mode)) for r, w in zip(rigs, workers,
                                                                         strict=True)})
        detail = "; ".join(f"{_who(w)}: {r.get('detail', '')}".rstrip(": ")
                           for r, w in zip(rigs, workers, strict=True))
        return RigStatus(mode=modes[0] if len(modes) == 1 else ", ".join(modes),
                         connected=any(bool(r.get("connected")) for r in rigs),
                         busy=any(bool(r.get("busy")) for r in rigs),
                         estopped=any(bool(r.get("estopped")) for r in rigs),
                         k_link_n_per_m=first.get("k_link_n_per_m"),
                         pressure_pa=first.get("pressure_pa"),
                         detail=f"{len(workers)} worker(s): {detail}")

    def held(self) -> str | None:
        for w in self.workers():
            reason = (w.status or {}).get("held")
            if reason:
                return str(reason)
        return None

    def run(self, spec: MotionSpec | ImpactSpec, sink: RunSink,
            should_abort: Callable[[], bool], speed_limit: SpeedLimit | None) -> RunOutcome:
        raise RuntimeError("an API process runs nothing: the workers do")

    def estop(self, timeout_s: float = 0.5) -> EstopResult:  # pragma: no cover - see below
        raise RuntimeError("use fleet.estop_workers, which knows who asked")

    def reset(self) -> None:  # pragma: no cover - see rig_control.reset
        raise RuntimeError("use fleet.broadcast(CommandAction.RESET)")


def connection_budget(engine: Engine) -> str | None:
    """On PostgreSQL, a warning when the VSL Lab processes connected to the server (each may
    hold ``PG_POOL_SIZE + PG_MAX_OVERFLOW`` connections) and the server's other clients could
    need more connections than its ``max_connections`` less the superusers' reserve; None when
    they fit (and always on SQLite). Each process checks at its start, so the last process to
    start sees every other one (each is counted once it holds a connection)."""
    if engine.dialect.name != "postgresql":
        return None
    per_process = PG_POOL_SIZE + PG_MAX_OVERFLOW
    with engine.connect() as conn:
        limit = int(conn.execute(text("SHOW max_connections")).scalar_one())
        reserved = int(conn.execute(text("SHOW superuser_reserved_connections")).scalar_one())
        own = str(conn.execute(text("SHOW application_name")).scalar_one())
        rows = [str(name) for name in conn.execute(text(
            "SELECT application_name FROM pg_stat_activity WHERE backend_type = "
            "'client backend' AND pid <> pg_backend_pid()")).scalars()]
    ours = {name for name in rows if name.startswith(PG_APPLICATION + "/")} | {own}
    others = sum(1 for name in rows if not name.startswith(PG_APPLICATION + "/"))
    need, room = len(ours) * per_process + others, limit - reserved
    if need <= room:
        return None
    return (f"PostgreSQL allows {limit} connections ({reserved} reserved for superusers), but "
            f"{len(ours)} VSL Lab process(es) may each open {per_process} "
            f"({PG_POOL_SIZE} pooled + {PG_MAX_OVERFLOW} overflow) and {others} other "
            f"connection(s) are open: {need} > {room}. Under load requests would wait and fail "
            f"with 'too many clients'; raise max_connections to at least {need + reserved} "
            "(postgresql.conf), run fewer processes, or put PgBouncer in between")


def check_connection_budget(engine: Engine) -> None:
    """Log :func:`connection_budget`'s warning, if any (a process's start must not fail on it:
    the database may be unreachable for a moment, and the pools only grow under load)."""
    try:
        warning = connection_budget(engine)
    except Exception:
        log.exception("could not compare the connection pools with max_connections")
        return
    if warning:
        log.warning("%s", warning)
