"""The queue worker: one item at a time on its rig, samples stored as they arrive.

Any number of workers (in any number of processes) may share one database: each claims items
atomically (:func:`vsl_lab.services.queue.claim_next`), holds a lease renewed by a heartbeat
(:mod:`vsl_lab.services.leases`), and obeys the commands (abort, e-stop, reset, resume) that
any API process sends it through the database within ``COMMAND_POLL_S``.

The public surface, which the Dask path (``services.compute``) uses as the loop does:
:meth:`Worker.claim` (items become :class:`Claim` objects, each with its own abort flag, known
to :meth:`Worker.abort` from the moment the claim commits), :meth:`Worker.execute` (one claim
on the rig), :meth:`Worker.finish` (record how a claim ended), :attr:`Worker.stopping` and
:meth:`Worker.idle`. A new kind of queued job is one entry of :attr:`Worker.handlers`.
"""

from __future__ import annotations

import dataclasses
import logging
import threading
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from pydantic import TypeAdapter, ValidationError
from sqlalchemy import select, update
from sqlalchemy.orm import Session, sessionmaker

import vsl_lab
from vsl_lab.db.models import Command, QueueItem, Run, utcnow
from vsl_lab.errors import Invalid
from vsl_lab.rig.base import Rig, RunOutcome
from vsl_lab.services import artifacts, leases, queue, series_sweep
from vsl_lab.services.events import EventBus
from vsl_lab.services.recovery import recover_interrupted  # noqa: F401 - re-exported
from vsl_lab.services.run_sink import (  # noqa: F401 - re-exported
    DbRunSink,
    SampleObserver,
    decode_chunk,
    encode_chunk,
)
from vsl_lab.services.validation import (
    DEFAULT_SPEED_MARGIN,
    RunBounds,
    active_model,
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
SWEEP_FIRST_S, SWEEP_EVERY_S = 60.0, 6 * 3600.0
"""When a worker first looks for orphaned series files after its start, and then how often
(``services.series_sweep``; several workers sweeping at once is harmless) [s]."""
COMPILING_AFTER_S = 0.5
"""The first item of a kind in a process: if no progress came this long after it started, a
progress event says the simulator is being compiled (numba, once per process and kind)."""
COMPILING_MESSAGE = ("compiling the simulator (first run of this kind since the worker "
                     "started; up to a minute after an update, then cached)")


@dataclasses.dataclass
class Claim:
    """A queue item this worker claimed: running, with its run, until :meth:`Worker.finish`.

    Each claim has its own abort flag, so an abort meant for one item is never cleared by
    claiming another, and one that arrives between the claim and the start is obeyed
    (the item ends ``aborted`` before the rig moves)."""

    item_id: int
    run_id: int | None
    kind: str
    spec: dict[str, Any]
    abort_reason: str | None = None
    _aborted: threading.Event = dataclasses.field(default_factory=threading.Event, repr=False)

    @property
    def aborted(self) -> bool:
        """True once an abort (or e-stop, or shutdown) was asked for this item."""
        return self._aborted.is_set()

    def abort(self, reason: str) -> None:
        if not self._aborted.is_set():
            self.abort_reason = reason
        self._aborted.set()


@dataclasses.dataclass(frozen=True)
class Series:
    """What the database records of a run's stored samples."""

    channels: tuple[str, ...]
    sample_rate_hz: float
    n_samples: int


Handler = Callable[["Worker", Claim], RunOutcome]
"""Runs one claimed item to its end (the worker records the outcome)."""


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
        self._thread: threading.Thread | None = None
        self._control: threading.Thread | None = None
        self._claims: dict[int, Claim] = {}
        self._claims_lock = threading.Lock()
        self._held: str | None = None
        self._lost_rig = False
        self._warm_kinds: set[str] = set()
        self.observer: SampleObserver | None = None
        self.compute: DaskCompute | None = None
        """A Dask cluster for the simulated items (``services.compute``), if configured."""
        self.handlers: dict[str, Handler] = {}
        """Queued jobs that are not an experiment on the rig, by kind: each runs a claim to
        its end; any other kind runs on the rig (:meth:`run_on_rig`)."""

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
        self._sweeper = threading.Thread(target=self._sweep_loop, name="vsl-lab-sweep",
                                         daemon=True)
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
        with self._claims_lock:
            return list(self._claims.values())

    @property
    def current_item_id(self) -> int | None:
        """The oldest item this worker runs (None: it runs nothing)."""
        claims = self.claims
        return claims[0].item_id if claims else None

    def abort(self, reason: str = "aborted", item_id: int | None = None) -> bool:
        """Ask the item ``item_id`` (None: every item this worker holds) to stop safely;
        False if it holds no such item."""
        with self._claims_lock:
            targets = [c for c in self._claims.values()
                       if item_id is None or c.item_id == item_id]
            for claim in targets:
                claim.abort(reason)
        return bool(targets)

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

    def _control_loop(self) -> None:
        next_beat = 0.0
        failing = False
        while not self._stop.is_set():
            try:
                self.obey_commands()
                if time.monotonic() >= next_beat:
                    next_beat = time.monotonic() + self.heartbeat_s
                    self._heartbeat()
                failing = False
            except Exception:  # a locked or full database: keep going, the lease tells
                if not failing:
                    log.exception("the worker's control thread could not reach the database")
                failing = True
            self._stop.wait(leases.COMMAND_POLL_S)

    def _sweep_loop(self) -> None:
        wait_s = SWEEP_FIRST_S
        while not self._stop.wait(wait_s):
            wait_s = SWEEP_EVERY_S
            try:
                series_sweep.sweep(artifacts.store_of(self.factory), self.factory)
            except Exception:  # the store or the database is away: try again next time
                log.exception("the sweep for orphaned series files failed")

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
        ids = [c.item_id for c in self.claims]
        if ids:
            with self.factory() as session:
                ours = set(session.scalars(select(QueueItem.id).where(
                    QueueItem.id.in_(ids), QueueItem.state == "running",
                    QueueItem.worker_id == self.worker_id)))
            for item_id in ids:
                if item_id not in ours and self.abort(
                        "aborted: the item was recovered by another process", item_id):
                    log.error("item %s was recovered by another process (this worker's lease "
                              "had expired); stopping it", item_id)

    def obey_commands(self) -> None:
        """Carry out the commands other processes sent this worker (the control thread does,
        every ``leases.COMMAND_POLL_S``)."""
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
            if self.abort(cmd.reason or f"aborted by {who}", cmd.item_id):
                return {"aborted": True}
            return {"aborted": False, "detail": f"item {cmd.item_id} is not running here"}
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
                mode = self.rig.status().mode
                runs = [self._new_run(item, mode) for item in items]
                session.add_all(r for r in runs if r is not None)
                session.flush()
                for item, run in zip(items, runs, strict=True):
                    item.run_id = run.id if run is not None else None
                session.flush()
                claims = [Claim(it.id, it.run_id, it.kind, dict(it.spec)) for it in items]
                events = [queue.item_event(it) for it in items]
                with self._claims_lock:  # before the commit: an abort from now on counts
                    self._claims.update((c.item_id, c) for c in claims)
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
                   sample_rate_hz=0.0, calibration_id=active_model().calibration_id,
                   **summary_columns(spec))

    def _forget(self, claims: list[Claim]) -> None:
        with self._claims_lock:
            for c in claims:
                self._claims.pop(c.item_id, None)

    def execute(self, claim: Claim) -> None:
        """Run a claimed item to its end and record how it ended."""
        handler = self.handlers.get(claim.kind, Worker.run_on_rig)
        try:
            outcome = handler(self, claim)
        except Exception as exc:
            log.exception("item %s failed", claim.item_id)
            outcome = RunOutcome("failed", {}, f"{type(exc).__name__}: {exc}")
        self.finish(claim, outcome)

    def run_on_rig(self, claim: Claim) -> RunOutcome:
        """The handler of experiments: the interlock's check at start, then the rig."""
        assert claim.run_id is not None
        spec = SPEC.validate_python(claim.spec)
        compiling = self._compiling_notice(claim)
        try:
            outcome, sink = self._check_and_run(claim, spec, compiling.cancel)
        finally:
            compiling.cancel()
        if sink is None:
            return outcome
        self._warm_kinds.add(claim.kind)
        try:
            sink.flush()
        except Exception as exc:
            log.exception("run %s: the last samples could not be stored", claim.run_id)
            outcome = RunOutcome("failed", outcome.metrics, f"storing samples failed: {exc}")
        if outcome.status == "aborted" and claim.abort_reason and outcome.error and \
                outcome.error.startswith("aborted"):
            outcome.error = (claim.abort_reason if outcome.error != "aborted before it started"
                             else f"{claim.abort_reason} (before it started)")
        return outcome

    def _check_and_run(self, claim: Claim, spec: Any, started: Callable[[], object]
                       ) -> tuple[RunOutcome, DbRunSink | None]:
        """The interlock's check at start, then the rig (``started`` at its first progress);
        the sink is None when the item was refused before the rig was asked."""
        assert claim.run_id is not None
        model = active_model()  # read once: the check, the limit, the plant and the record agree
        self._record_calibration(claim.run_id, model.calibration_id)
        try:  # defence in depth: the queue may be older than the rules
            check_spec(spec, self.rig.limits, self.hic_max, bounds=self.bounds, model=model)
        except Invalid as exc:
            return RunOutcome("failed", {}, "refused at start by the safety interlock: "
                              f"{exc.message}"), None
        sink = DbRunSink(self.factory, self.bus, claim.item_id, claim.run_id, self.observer,
                         self.chunk_seconds, on_progress=started)
        try:
            limit = speed_limit_for(spec, self.rig.limits, self.hic_max, self.speed_margin,
                                    model=model)
            if claim.aborted:  # aborted (or e-stopped) between its claim and here
                return RunOutcome("aborted", {}, "aborted before it started"), sink
            pin = getattr(self.rig, "pin_model", None)  # the simulated rig runs this model
            if pin is not None:
                pin(model.model)
            try:
                return self.rig.run(spec, sink, lambda: claim.aborted, limit), sink
            finally:
                if pin is not None:
                    pin(None, pinned=False)
        except Exception as exc:
            log.exception("run %s failed", claim.run_id)
            return RunOutcome("failed", {}, f"{type(exc).__name__}: {exc}"), sink

    def _record_calibration(self, run_id: int, calibration_id: int | None) -> None:
        """The run records the calibration it is checked and run with (an activation between
        its claim and its start changes it)."""
        with self.factory() as session:  # a read; the write only if it changed (rare)
            recorded = session.scalar(select(Run.calibration_id).where(Run.id == run_id))
        if recorded != calibration_id:
            with self.factory.begin() as session:
                session.execute(update(Run).where(Run.id == run_id)
                                .values(calibration_id=calibration_id))

    def _compiling_notice(self, claim: Claim) -> threading.Timer:
        """A timer that, unless cancelled by the run's first progress, publishes that the
        simulator is compiling (the first item of each kind in this process only)."""
        def notice() -> None:
            try:
                self.bus.progress(claim.item_id, {
                    "run_id": claim.run_id, "percent": 0.0, "live": {}, "stage": "compiling",
                    "message": COMPILING_MESSAGE}, final=True)
            except Exception:
                log.exception("could not publish the compiling notice")

        timer = threading.Timer(COMPILING_AFTER_S, notice)
        timer.daemon = True
        if claim.kind not in self._warm_kinds:
            timer.start()
        return timer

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
            for attempt in range(5):
                try:
                    self._record_ends(ends)
                    return
                except Exception as exc:
                    log.exception("items %s: storing their end failed (attempt %d)",
                                  [c.item_id for c, _, _ in ends], attempt + 1)
                    ends = [(c, RunOutcome("failed", {}, f"storing the run failed: {exc}"),
                             None) for c, _, _ in ends]
                    self._stop.wait(0.5 * (attempt + 1))
        finally:
            self._forget([c for c, _, _ in ends])

    def _record_ends(self, ends: list[tuple[Claim, RunOutcome, Series | None]]) -> None:
        events: list[tuple[str, dict[str, Any]]] = []
        with self.factory.begin() as session:
            item_ids = [c.item_id for c, _, _ in ends]
            run_ids = [c.run_id for c, _, _ in ends if c.run_id is not None]
            items = {it.id: it for it in session.scalars(
                select(QueueItem).where(QueueItem.id.in_(item_ids)))}
            runs = {r.id: r for r in session.scalars(select(Run).where(Run.id.in_(run_ids)))}
            for claim, outcome, series in ends:
                run = runs.get(claim.run_id) if claim.run_id is not None else None
                event = self._record_end(items[claim.item_id], run, claim, outcome, series)
                if event is not None:
                    progress = self.bus.progress_event(claim.item_id, {
                        "run_id": claim.run_id, "percent": 100.0, "live": {},
                        "stage": "ended"}, final=True)
                    events += [*([progress] if progress else []), ("item", event)]
        self.bus.publish_many(events)

    def _record_end(self, item: QueueItem, run: Run | None, claim: Claim, outcome: RunOutcome,
                    series: Series | None) -> dict[str, Any] | None:
        if item.state != "running" or item.worker_id != self.worker_id:
            log.error("item %s is %s (worker %s) now; its end (%s) is not recorded",
                      claim.item_id, item.state, item.worker_id, outcome.status)
            return None
        if run is not None:
            metrics = dict(outcome.metrics)
            extra: dict[str, Any] = metrics.pop("extra", {})
            run.status, run.error, run.finished_at = outcome.status, outcome.error, utcnow()
            run.metrics_extra, run.gaps = extra, outcome.gaps
            if series is not None:
                run.channels, run.sample_rate_hz = list(series.channels), series.sample_rate_hz
                run.n_samples = series.n_samples
            for name in METRIC_COLUMNS:
                if name in metrics and metrics[name] is not None:
                    setattr(run, name, float(metrics[name]))
        item.state, item.error, item.finished_at = outcome.status, outcome.error, utcnow()
        if outcome.status == "completed":
            item.progress = 1.0
        return queue.item_event(item)
