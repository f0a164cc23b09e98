"""The queue worker: one thread, one item at a time on the rig, samples stored as they arrive."""

from __future__ import annotations

import logging
import threading
from typing import Any

from pydantic import TypeAdapter
from sqlalchemy import select, update
from sqlalchemy.orm import Session, sessionmaker

import vsl_lab
from vsl_lab.db.models import QueueItem, Run, utcnow
from vsl_lab.errors import Invalid
from vsl_lab.rig.base import Rig, RunOutcome
from vsl_lab.services import queue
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

log = logging.getLogger(__name__)
SPEC = TypeAdapter(ExperimentSpec)
METRIC_COLUMNS = ("hic15", "hic15_first_phase", "peak_force_n", "peak_head_accel_g",
                  "tip_deflection_rms_mm", "tracking_error_rms_rad", "tracking_error_max_rad",
                  "peak_speed_rad_s", "peak_torque_nm", "duration_s")


class Worker:
    """Runs queued items on the rig until stopped; ``abort()`` stops the running one safely."""

    def __init__(self, factory: sessionmaker[Session], rig: Rig, bus: EventBus,
                 chunk_seconds: float = 0.25, hic_max: float = 0.01,
                 bounds: RunBounds | None = None,
                 speed_margin: float = DEFAULT_SPEED_MARGIN) -> None:
        self.factory, self.rig, self.bus = factory, rig, bus
        self.chunk_seconds = chunk_seconds
        self.hic_max = hic_max
        """Every item is checked again against the interlock just before it starts, and the
        rig supervises the speed limit that follows from it."""
        self.bounds = bounds
        self.speed_margin = speed_margin
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._abort = threading.Event()
        self._abort_reason: str | None = None
        self._thread: threading.Thread | None = None
        self.current_item_id: int | None = None
        self._held: str | None = None
        self.observer: SampleObserver | None = None

    def start(self) -> None:
        self._thread = threading.Thread(target=self._loop, name="vsl-lab-worker", daemon=True)
        self._thread.start()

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

    def _loop(self) -> None:
        while not self._stop.is_set():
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

    def _claim(self) -> int | None:
        if self._held is not None or not self.rig.ready():
            return None
        with self.factory.begin() as session:
            if queue.is_paused(session):
                return None
            item = session.scalar(select(QueueItem).where(QueueItem.state == "queued")
                                  .order_by(QueueItem.position).limit(1))
            if item is None:
                return None
            spec = SPEC.validate_python(item.spec)
            run = Run(status="running", spec=item.spec, rig_mode=self.rig.status().mode,
                      software_version=vsl_lab.__version__, started_at=utcnow(), channels=[],
                      sample_rate_hz=0.0, **summary_columns(spec))
            session.add(run)
            session.flush()
            item.state, item.position, item.started_at, item.run_id = (
                "running", None, utcnow(), run.id)
            session.flush()
            queue._renumber(session)
            self.current_item_id = item.id
            event = queue.item_event(item)
        self._abort.clear()
        self._abort_reason = None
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


def recover_interrupted(factory: sessionmaker[Session]) -> int:
    """After a crash: mark running items and runs ``interrupted``; their samples stay."""
    with factory.begin() as session:
        items = list(session.scalars(select(QueueItem).where(QueueItem.state == "running")))
        for item in items:
            item.state, item.finished_at = "interrupted", utcnow()
            item.error = "the server stopped while this ran; samples up to then are kept"
            if item.run_id is not None:
                run = session.get(Run, item.run_id)
                if run is not None:
                    run.status, run.error, run.finished_at = "interrupted", item.error, utcnow()
        session.execute(update(Run).where(Run.status == "running")
                        .values(status="interrupted", finished_at=utcnow()))
        return len(items)
