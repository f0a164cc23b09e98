"""The queue worker: one item at a time on its rig, samples stored as they arrive.

Any number of workers (in any number of processes) may share one database: each claims items
atomically (:func:`vsl_lab.services.queue.claim_next`), holds a lease renewed by a heartbeat
(:mod:`vsl_lab.services.leases`), and obeys the commands (abort, e-stop, reset, resume) that
any API process sends it through the database within ``COMMAND_POLL_S``.
"""

from __future__ import annotations

import dataclasses
import logging
import threading
import time
from typing import TYPE_CHECKING, Any

from pydantic import TypeAdapter
from sqlalchemy import select, update
from sqlalchemy.orm import Session, sessionmaker

import vsl_lab
from vsl_lab.db.engine import lock_table
from vsl_lab.db.models import FINISHED_STATES, Command, QueueItem, Run, utcnow
from vsl_lab.errors import Invalid
from vsl_lab.rig.base import Rig, RunOutcome
from vsl_lab.services import leases, queue
from vsl_lab.services.events import EventBus
from vsl_lab.services.run_sink import (  # noqa: F401 - re-exported
    DbRunSink,
    SampleObserver,
    decode_chunk,
    encode_chunk,
)
from vsl_lab.services.validation import (
    DEFAULT_SPEED_MARGIN,
    RunBounds,
    check_spec,
    speed_limit_for,
)
from vsl_lab.specs import ExperimentSpec, summary_columns

if TYPE_CHECKING:
    from vsl_lab.services.compute import DaskCompute

log = logging.getLogger(__name__)
SPEC = TypeAdapter(ExperimentSpec)
METRIC_COLUMNS = ("hic15", "hic15_first_phase", "peak_force_n", "peak_head_accel_g",
                  "tip_deflection_rms_mm", "tracking_error_rms_rad", "tracking_error_max_rad",
                  "peak_speed_rad_s", "peak_torque_nm", "duration_s")


class Worker:
    """Runs queued items on the rig until stopped; ``abort()`` stops the running one safely.

    Two threads: the loop claims and runs items; the control thread obeys commands from the
    database every ``leases.COMMAND_POLL_S`` and renews the worker's lease (and, with
    ``exclusive_rig``, the rig's) every ``heartbeat_s``.
    """

    def __init__(self, factory: sessionmaker[Session], rig: Rig, bus: EventBus,
                 chunk_seconds: float = 0.25, hic_max: float = 0.01,
                 bounds: RunBounds | None = None,
                 speed_margin: float = DEFAULT_SPEED_MARGIN, *, rig_name: str = "sim",
                 exclusive_rig: bool = False, lease_s: float = 10.0,
                 estop_timeout_s: float = 0.5) -> None:
        self.factory, self.rig, self.bus = factory, rig, bus
        self.chunk_seconds = chunk_seconds
        self.hic_max = hic_max
        """Every item is checked again against the interlock just before it starts, and the
        rig supervises the speed limit that follows from it."""
        self.bounds = bounds
        self.speed_margin = speed_margin
        self.rig_name = rig_name
        self.exclusive_rig = exclusive_rig
        """A bridged rig has exactly one worker: this one holds its lease (see ``leases``)."""
        self.lease_s = lease_s
        self.heartbeat_s = min(1.0, lease_s / 5)
        self.estop_timeout_s = estop_timeout_s
        self.worker_id: str | None = None
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._abort = threading.Event()
        self._abort_reason: str | None = None
        self._thread: threading.Thread | None = None
        self._control: threading.Thread | None = None
        self.current_item_id: int | None = None
        self._held: str | None = None
        self._lost_rig = False
        self.observer: SampleObserver | None = None
        self.compute: DaskCompute | None = None
        """A Dask cluster for the simulated items (``services.compute``), if configured."""

    def register(self) -> str:
        """Make this worker known in the database (and take the rig's lease if exclusive;
        ``leases.RigTaken`` if another live worker holds it)."""
        if self.worker_id is None:
            worker_id = leases.register(self.factory, self.rig_name, self.rig.status().mode,
                                        self.lease_s)
            if self.exclusive_rig:
                try:
                    leases.acquire_rig(self.factory, self.rig_name, worker_id, self.lease_s)
                except leases.RigTaken:
                    leases.retire(self.factory, worker_id)
                    raise
            self.worker_id = worker_id
        return self.worker_id

    def start(self) -> None:
        self.register()
        self._thread = threading.Thread(target=self._loop, name="vsl-lab-worker", daemon=True)
        self._control = threading.Thread(target=self._control_loop, name="vsl-lab-control",
                                         daemon=True)
        self._thread.start()
        self._control.start()

    def notify(self) -> None:
        self._wake.set()

    def hold(self, reason: str) -> None:
        """Start nothing new until :meth:`release` (an e-stop's hold, kept in memory so that
        it holds even when the database cannot be written)."""
        self._held = reason

    def release(self) -> None:
        self._held = None

    @property
    def held(self) -> str | None:
        """Why the worker holds the queue (None: it does not)."""
        return self._held

    def abort(self, reason: str = "aborted") -> bool:
        """Ask the running item to stop safely; False if nothing is running."""
        if self.current_item_id is None:
            return False
        self._abort_reason = reason
        self._abort.set()
        return True

    def stop(self, timeout_s: float = 30.0) -> None:
        """Stop the worker; a running item is stopped safely and marked aborted."""
        self._stop.set()
        self.abort("aborted: the server shut down")
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
        if self._control is not None:
            self._control.join(5.0)
        if self.worker_id is not None:
            try:
                leases.retire(self.factory, self.worker_id)
            except Exception:
                log.exception("could not end the worker's lease (it expires by itself)")

    def status(self) -> dict[str, Any]:
        """What the heartbeat records: the rig's status and limits, the hold, the item."""
        try:
            rig = dataclasses.asdict(self.rig.status())
        except Exception as exc:  # the status must not stop the heartbeat
            rig = {"mode": self.rig_name, "connected": False, "busy": False, "estopped": False,
                   "detail": f"status failed: {exc}"}
        return {"rig": rig, "limits": dataclasses.asdict(self.rig.limits), "held": self._held,
                "item_id": self.current_item_id}

    def _loop(self) -> None:
        while not self._stop.is_set():
            if self.compute is not None and self.compute.step(self):
                continue
            try:
                item_id = self._claim()
            except Exception:  # a locked database, say: log and retry
                log.exception("could not claim the next queue item")
                item_id = None
            if item_id is None:
                self._wake.wait(0.25)
                self._wake.clear()
                continue
            self._execute(item_id)

    def _control_loop(self) -> None:
        next_beat = 0.0
        failing = False
        while not self._stop.is_set():
            try:
                self._obey_commands()
                if time.monotonic() >= next_beat:
                    next_beat = time.monotonic() + self.heartbeat_s
                    self._heartbeat()
                failing = False
            except Exception:  # a locked or full database: keep going, the lease tells
                if not failing:
                    log.exception("the worker's control thread could not reach the database")
                failing = True
            self._stop.wait(leases.COMMAND_POLL_S)

    def _heartbeat(self) -> None:
        assert self.worker_id is not None
        leases.heartbeat(self.factory, self.worker_id, self.lease_s, self.status())
        if self.exclusive_rig and not leases.renew_rig(self.factory, self.rig_name,
                                                       self.worker_id, self.lease_s):
            if not self._lost_rig:
                log.error("this worker lost the lease on the rig %s; it stops using it",
                          self.rig_name)
            self._lost_rig = True
            self.abort("aborted: this worker lost the rig's lease")
        item_id = self.current_item_id
        if item_id is not None:
            with self.factory() as session:
                item = session.get(QueueItem, item_id)
                ours = (item is not None and item.state == "running"
                        and item.worker_id == self.worker_id)
            if not ours and self.current_item_id == item_id:
                log.error("item %s was recovered by another process (this worker's lease had "
                          "expired); stopping it", item_id)
                self.abort("aborted: the item was recovered by another process")

    def _obey_commands(self) -> None:
        assert self.worker_id is not None
        with self.factory() as session:
            commands = leases.pending(session, self.worker_id)
        for cmd in commands:
            result = self._obey(cmd)
            # the status first, so that whoever sees the answer also sees e.g. the e-stop
            leases.heartbeat(self.factory, self.worker_id, self.lease_s, self.status())
            leases.complete(self.factory, cmd.id, result)

    def _obey(self, cmd: Command) -> dict[str, Any]:
        who = cmd.actor
        if cmd.action == "estop":
            self.hold("e-stop: the queue stays paused until an operator resumes it")
            self.abort(f"e-stop by {who}")  # a flag: the rig is told at once, next line
            result = self.rig.estop(self.estop_timeout_s)
            log.warning("e-stop by %s (via the database): %s (%s)", who,
                        "confirmed" if result.confirmed else "NOT CONFIRMED by the rig",
                        result.detail)
            return {"confirmed": result.confirmed, "detail": result.detail}
        if cmd.action == "abort":
            if cmd.item_id is not None and cmd.item_id != self.current_item_id:
                return {"aborted": False, "detail": f"item {cmd.item_id} is not running here"}
            return {"aborted": self.abort(cmd.reason or f"aborted by {who}")}
        if cmd.action == "reset":
            try:
                self.rig.reset()
            except Exception as exc:
                return {"reset": False, "detail": f"{type(exc).__name__}: {exc}"}
            self.notify()
            return {"reset": True}
        if cmd.action == "resume":
            self.release()
            self.notify()
            return {"resumed": True}
        return {"detail": f"unknown command {cmd.action!r}"}

    def _claim(self) -> int | None:
        if (self._held is not None or self._lost_rig or self.worker_id is None
                or not self.rig.ready()):
            return None
        with self.factory() as session:  # a read first: no write lock while idle
            if queue.is_paused(session) or session.scalar(
                    select(QueueItem.id).where(QueueItem.state == "queued").limit(1)) is None:
                return None
        with self.factory.begin() as session:
            if queue.is_paused(session):
                return None
            if self.exclusive_rig and not leases.holds_rig(session, self.rig_name,
                                                           self.worker_id):
                return None
            self._abort.clear()  # before the item is ours: an abort from now on counts
            self._abort_reason = None
            item = queue.claim_next(session, self.worker_id)
            if item is None:
                return None
            spec = SPEC.validate_python(item.spec)
            run = Run(status="running", spec=item.spec, rig_mode=self.rig.status().mode,
                      software_version=vsl_lab.__version__, started_at=utcnow(), channels=[],
                      sample_rate_hz=0.0, **summary_columns(spec))
            session.add(run)
            session.flush()
            item.run_id = run.id
            session.flush()
            self.current_item_id = item.id
            event = queue.item_event(item)
        self.bus.publish("item", event)
        return int(event["item_id"])

    def _execute(self, item_id: int) -> None:
        with self.factory() as session:
            item = session.get(QueueItem, item_id)
            assert item is not None and item.run_id is not None
            spec, run_id = SPEC.validate_python(item.spec), item.run_id
        try:  # defence in depth: the queue may be older than the rules
            check_spec(spec, self.rig.limits, self.hic_max, bounds=self.bounds)
        except Invalid as exc:
            self._finish(item_id, run_id, RunOutcome(
                "failed", {}, f"refused at start by the safety interlock: {exc.message}"))
            self.current_item_id = None
            return
        sink = DbRunSink(self.factory, self.bus, item_id, run_id, self.observer,
                         self.chunk_seconds)
        try:
            limit = speed_limit_for(spec, self.rig.limits, self.hic_max, self.speed_margin)
            if self._abort.is_set():  # aborted (or e-stopped) between its claim and here
                outcome = RunOutcome("aborted", {}, "aborted before it started")
            else:
                outcome = self.rig.run(spec, sink, self._abort.is_set, limit)
        except Exception as exc:
            log.exception("run %s failed", run_id)
            outcome = RunOutcome("failed", {}, f"{type(exc).__name__}: {exc}")
        try:
            sink.flush()
        except Exception as exc:
            log.exception("run %s: the last samples could not be stored", run_id)
            outcome = RunOutcome("failed", outcome.metrics, f"storing samples failed: {exc}")
        if outcome.status == "aborted" and self._abort_reason and outcome.error and \
                outcome.error.startswith("aborted"):
            outcome.error = self._abort_reason
        for attempt in range(5):  # the final status must land, or a restart marks it
            try:
                self._finish(item_id, run_id, outcome)
                break
            except Exception as exc:
                log.exception("run %s: storing its end failed (attempt %d)", run_id, attempt + 1)
                outcome = RunOutcome("failed", {}, f"storing the run failed: {exc}")
                self._stop.wait(0.5 * (attempt + 1))
        self.current_item_id = None

    def _finish(self, item_id: int, run_id: int, outcome: RunOutcome) -> None:
        metrics = dict(outcome.metrics)
        extra: dict[str, Any] = metrics.pop("extra", {})
        with self.factory.begin() as session:
            run = session.get(Run, run_id)
            item = session.get(QueueItem, item_id)
            assert run is not None and item is not None
            if item.state != "running" or item.worker_id != self.worker_id:
                log.error("item %s is %s (worker %s) now; its end (%s) is not recorded",
                          item_id, item.state, item.worker_id, outcome.status)
                return
            run.status, run.error, run.finished_at = outcome.status, outcome.error, utcnow()
            run.metrics_extra, run.gaps = extra, outcome.gaps
            for name in METRIC_COLUMNS:
                if name in metrics and metrics[name] is not None:
                    setattr(run, name, float(metrics[name]))
            item.state, item.error, item.finished_at = outcome.status, outcome.error, utcnow()
            if outcome.status == "completed":
                item.progress = 1.0
            event = queue.item_event(item)
        self.bus.progress(item_id, {"run_id": run_id, "percent": 100.0, "live": {}},
                          final=True)
        self.bus.publish("item", event)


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
