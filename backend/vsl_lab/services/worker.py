"""The queue worker: one item at a time on its rig, samples stored as they arrive.

Any number of workers (in any number of processes) may share one database: each claims items
atomically (:func:`vsl_lab.services.queue.claim_next`), holds a lease renewed by a heartbeat
(:mod:`vsl_lab.services.leases`), and obeys the commands (abort, e-stop, reset, resume) that
any API process sends it through the database within ``COMMAND_POLL_S``.

The public surface, which the Dask path (``services.compute``) uses as the loop does, through
:class:`~vsl_lab.services.execution.ports.ClaimQueue`: :meth:`Worker.claim` (items become
:class:`Claim` objects, each with its own abort flag, known to :meth:`Worker.abort` from the
moment the claim commits), :meth:`Worker.execute` (one claim on the rig),
:meth:`Worker.finish` (record how a claim ended), :attr:`Worker.stopping` and
:meth:`Worker.idle`. A new kind of queued job is one entry of :attr:`Worker.handlers`; it sees
a :class:`~vsl_lab.services.execution.context.JobContext`, not the worker.

Beside it: :mod:`~vsl_lab.services.claims` (the claim and series records),
:mod:`~vsl_lab.services.claim_registry` (the claims a worker holds),
:mod:`~vsl_lab.services.worker_control` (its control thread: commands, heartbeat, leases) and
:mod:`~vsl_lab.services.worker_commands` (what it does with a command),
:mod:`~vsl_lab.services.rig_runs` (the handler of experiments: the pipeline of
``services.execution`` on the rig), :mod:`~vsl_lab.services.run_ends` (recording how items
ended).
"""

from __future__ import annotations

import dataclasses
import logging
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from pydantic import TypeAdapter, ValidationError
from sqlalchemy import select
from sqlalchemy.orm import Session, sessionmaker

import vsl_lab
from vsl_lab.db.models import QueueItem, Run, utcnow
from vsl_lab.rig.base import Rig, RunOutcome
from vsl_lab.services import (
    estop_barrier,
    leases,
    queue,
    rig_runs,
    run_ends,
    series_sweep,
    worker_control,
)
from vsl_lab.services.artifacts import SeriesStore
from vsl_lab.services.claim_registry import ClaimRegistry
from vsl_lab.services.claims import Claim, Series
from vsl_lab.services.events import EventBus
from vsl_lab.services.execution.context import JobContext, RunContext
from vsl_lab.services.execution.policy import SafetyPolicy
from vsl_lab.services.execution.ports import Stepper
from vsl_lab.services.recovery import recover_interrupted  # noqa: F401 - re-exported
from vsl_lab.services.rig_runs import RigRunner
from vsl_lab.services.run_sink import (  # noqa: F401 - re-exported
    DbRunSink,
    SampleObserver,
    decode_chunk,
    encode_chunk,
)
from vsl_lab.services.validation import NOMINAL, ActiveModel
from vsl_lab.specs import ExperimentSpec, summary_columns

log = logging.getLogger(__name__)
SPEC = TypeAdapter(ExperimentSpec)

class _Withdrawn(Exception):
    """A claim saw a pause, a hold or a lost rig lease once it held the queue's lock: its
    transaction is rolled back."""


Handler = Callable[[JobContext, Claim], RunOutcome]
"""Runs one claimed job to its end (the worker records the outcome)."""


@dataclass(frozen=True)
class WorkerConfig:
    """How a worker holds its rig and reports: settings ``rig``, ``chunk_seconds``,
    ``worker_lease_s``, ``estop_timeout_s``."""

    chunk_seconds: float = 0.25
    """Seconds of samples per block from the rig, and per chunk stored [s]."""
    rig_name: str = "sim"
    exclusive_rig: bool = False
    """A bridged rig has exactly one worker: this one holds its lease (see ``leases``)."""
    lease_s: float = 10.0
    """How long the worker's lease (and the rig's) lasts without a heartbeat [s]."""
    estop_timeout_s: float = 0.5
    """How long the rig may take to confirm an e-stop [s]."""


class Worker:
    """Runs queued items on the rig until stopped; ``abort()`` stops the running one safely.

    Two threads: the loop claims and runs items; the control thread obeys commands from the
    database every ``leases.COMMAND_POLL_S`` and renews the worker's lease (and, with
    ``exclusive_rig``, the rig's) every ``heartbeat_s``.
    """

    def __init__(self, factory: sessionmaker[Session], rig: Rig, bus: EventBus,
                 policy: SafetyPolicy | None = None, config: WorkerConfig | None = None, *,
                 store: SeriesStore,
                 models: Callable[[], ActiveModel] | None = None) -> None:
        """``policy``: every item is checked again against it just before it starts, and the
        rig supervises the speed limit that follows; ``store``: where runs' series go;
        ``models``: the lab's active calibration (default: the nominal model)."""
        self.factory, self.rig, self.bus = factory, rig, bus
        self.config = config = config or WorkerConfig()
        self.policy = policy or SafetyPolicy(limits=rig.limits)
        self.rig_name = config.rig_name
        self.exclusive_rig = config.exclusive_rig
        self.lease_s = config.lease_s
        self.heartbeat_s = min(1.0, config.lease_s / 5)
        self.estop_timeout_s = config.estop_timeout_s
        self.job = JobContext(factory, bus, store)
        """What a job handler sees."""
        self.models: Callable[[], ActiveModel] = models or (lambda: NOMINAL)
        self.runner = RigRunner(rig, self.policy, self.models, self.job, config.chunk_seconds)
        """The handler of experiments' context (``services.rig_runs``)."""
        self.worker_id: str | None = None
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._control: threading.Thread | None = None
        self._claims = ClaimRegistry()
        self._held: str | None = None
        self._lost_rig = False
        self.let_go_of_rig = False
        """True once this worker closed its rig after another worker took the rig's lease
        (``vsl-lab worker`` then exits)."""
        self.compute: Stepper | None = None
        """A Dask cluster for the simulated items (``services.compute``), if configured."""
        self.handlers: dict[str, Handler] = {}
        """Queued jobs that are not an experiment on the rig, by kind: each runs a claim to
        its end; any other kind runs on the rig (:func:`~vsl_lab.services.rig_runs.run_on_rig`)."""

    @property
    def store(self) -> SeriesStore:
        """Where the runs' series are stored."""
        return self.job.store

    @property
    def observer(self) -> SampleObserver | None:
        """Shown every block of samples as it arrives (the 3D viewer)."""
        return self.runner.observer

    @observer.setter
    def observer(self, observer: SampleObserver | None) -> None:
        self.runner.observer = observer

    def run_context(self) -> RunContext:
        """The pipeline's context for an item starting now."""
        return self.runner.context()

    def runs_itself(self, claim: Claim) -> bool:
        """Items this worker runs itself rather than hand to a cluster: paced ones (on its
        rig) and jobs that are no simulation (e.g. a calibration, :attr:`handlers`)."""
        return bool(claim.spec.get("realtime", False)) or claim.kind in self.handlers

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
        self._control = threading.Thread(target=worker_control.control_loop,
                                         args=(self, self._stop), name="vsl-lab-control",
                                         daemon=True)
        self._sweeper = threading.Thread(
            target=series_sweep.sweep_every, args=(self.store, self.factory, self._stop.wait),
            name="vsl-lab-sweep", daemon=True)
        self._thread.start()
        self._control.start()
        self._sweeper.start()

    def notify(self) -> None:
        self._wake.set()

    def idle(self, timeout_s: float = 0.25) -> None:
        """Wait until :meth:`notify` (an item was submitted here) or ``timeout_s``."""
        self._wake.wait(timeout_s)
        self._wake.clear()

    @property
    def stopping(self) -> bool:
        """True once :meth:`stop` was called."""
        return self._stop.is_set()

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

    # -- the items this worker holds ----------------------------------------------------
    @property
    def claims(self) -> list[Claim]:
        """The items claimed and not yet finished, oldest first."""
        return self._claims.all()

    @property
    def current_item_id(self) -> int | None:
        """The oldest item this worker runs (None: it runs nothing)."""
        claims = self.claims
        return claims[0].item_id if claims else None

    def abort(self, reason: str = "aborted", item_id: int | None = None) -> bool:
        """Ask the item ``item_id`` (None: every item this worker holds) to stop safely;
        False if it holds no such item."""
        return self._claims.abort(reason, item_id)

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

    # -- the two threads ------------------------------------------------------------------
    def _loop(self) -> None:
        while not self._stop.is_set():
            if self._lost_rig and not self.claims:
                self._let_go_of_rig()
                self.idle()
                continue
            if self.compute is not None and self.compute.step(self):
                continue
            try:
                claimed = self.claim()
            except Exception:  # a locked database, say: log and retry
                log.exception("could not claim the next queue item")
                claimed = []
            if not claimed:
                self.idle()
                continue
            self.execute(claimed[0])

    def _let_go_of_rig(self) -> None:
        """Another worker holds the rig's lease now (this one's expired, e.g. it hung): close
        the link to the rig, so that this worker no longer competes for it (its bridge would
        reconnect for as long as it runs), once its items have ended."""
        if self.let_go_of_rig:
            return
        self.let_go_of_rig = True
        log.error("this worker no longer drives the rig %s (another worker holds its lease); "
                  "its link to the rig is closed", self.rig_name)
        try:
            self.rig.close()
        except Exception:
            log.exception("closing the link to the rig failed")

    def lose_rig(self) -> None:
        """Another worker took the rig's lease: stop using the rig (the items end, then the
        link closes, see ``_let_go_of_rig``)."""
        if not self._lost_rig:
            log.error("this worker lost the lease on the rig %s; it stops using it",
                      self.rig_name)
        self._lost_rig = True
        self.abort("aborted: this worker lost the rig's lease")

    def obey_commands(self) -> None:
        """Carry out the commands other processes sent this worker (the control thread does,
        every ``leases.COMMAND_POLL_S``)."""
        worker_control.obey_commands(self)

    # -- claim, execute, finish -----------------------------------------------------------
    def claim(self, limit: int = 1) -> list[Claim]:
        """Claim up to ``limit`` queued items in order, in one transaction, each with a new
        run; empty when the queue is empty or paused, the worker held, or the rig not ready.
        Each claim is known to :meth:`abort` before the claim commits."""
        if (self._held is not None or self._lost_rig or self.worker_id is None
                or self._stop.is_set() or not self.rig.ready()):
            return []
        with self.factory() as session:  # a read first: no write lock while idle
            if queue.is_paused(session) or session.scalar(
                    select(QueueItem.id).where(QueueItem.state == "queued").limit(1)) is None:
                return []
        claims: list[Claim] = []
        try:
            with self.factory.begin() as session:
                if queue.is_paused(session):
                    return []
                if self.exclusive_rig and not leases.holds_rig(session, self.rig_name,
                                                               self.worker_id):
                    return []
                items = queue.claim_next(session, self.worker_id, limit)
                if items and not leases.renew_for_claim(session, self.worker_id, self.lease_s):
                    raise _Withdrawn  # this worker's lease was ended: it claims nothing
                mode = self.rig.status().mode
                runs = [self._new_run(item, mode) for item in items]
                session.add_all(r for r in runs if r is not None)
                session.flush()
                for item, run in zip(items, runs, strict=True):
                    item.run_id = run.id if run is not None else None
                session.flush()
                claims = [Claim(it.id, it.run_id, it.kind, dict(it.spec)) for it in items]
                events = [queue.item_event(it) for it in items]
                self._claims.add(claims)  # before the commit: an abort from now on counts
                # Read again now that the claim holds the queue's lock and abort() knows
                # it: a pause, an e-stop in flight (or one for this worker not yet obeyed)
                # or a lost rig lease while it waited for the lock is seen here, and an
                # e-stop's hold (it holds, then aborts) is either seen here or finds these
                # claims to abort. Either way the claim does not start.
                if items and (self._held is not None or self._lost_rig or
                              estop_barrier.claims_barred(session, self.worker_id)):
                    raise _Withdrawn
        except _Withdrawn:
            self._forget(claims)
            return []
        except BaseException:
            self._forget(claims)
            raise
        self.bus.publish_many([("item", event) for event in events])
        return claims

    def _new_run(self, item: QueueItem, rig_mode: str) -> Run | None:
        """The run record of an experiment (None for a job that is no experiment)."""
        try:
            spec = SPEC.validate_python(item.spec)
        except ValidationError:
            if item.kind in self.handlers:
                return None
            raise
        return Run(status="running", spec=item.spec, rig_mode=rig_mode,
                   software_version=vsl_lab.__version__, started_at=utcnow(), channels=[],
                   sample_rate_hz=0.0, calibration_id=self.models().calibration_id,
                   campaign_id=item.campaign_id, **summary_columns(spec))

    def _forget(self, claims: list[Claim]) -> None:
        self._claims.forget(claims)

    def execute(self, claim: Claim) -> None:
        """Run a claimed item to its end and record how it ended."""
        handler = self.handlers.get(claim.kind)
        try:
            outcome = (handler(self.job, claim) if handler is not None
                       else rig_runs.run_on_rig(self.runner, claim))
        except Exception as exc:
            log.exception("item %s failed", claim.item_id)
            outcome = RunOutcome("failed", {}, f"{type(exc).__name__}: {exc}")
        self.finish(claim, outcome)

    def finish(self, claim: Claim, outcome: RunOutcome, series: Series | None = None) -> None:
        """Record how a claimed item ended (``series``: its samples' description, when the
        run's series were stored elsewhere, e.g. by a cluster task); the claim is then no
        longer this worker's."""
        self.finish_many([(claim, outcome, series)])

    def finish_many(self, ends: list[tuple[Claim, RunOutcome, Series | None]]) -> None:
        """:meth:`finish` for several claims, in one transaction (retried, as the final
        status must land or a restart marks it interrupted; after five failures each claim
        ends ``failed`` on its own)."""
        try:
            run_ends.record_ends_retried(self.factory, self.bus, self.worker_id, ends,
                                         self._stop.wait)
        finally:
            self._forget([c for c, _, _ in ends])
