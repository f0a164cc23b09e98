"""Recording how claimed items ended: the queue item's state and the run's status, metrics
and series description, in one transaction for a batch, with their events."""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session, sessionmaker

from vsl_lab.db.models import QueueItem, Run, utcnow
from vsl_lab.rig.base import RunOutcome
from vsl_lab.services import queue
from vsl_lab.services.claims import Claim, Series
from vsl_lab.services.events import EventBus

log = logging.getLogger(__name__)
METRIC_COLUMNS = ("hic15", "hic15_first_phase", "peak_force_n", "peak_head_accel_g",
                  "tip_deflection_rms_mm", "tracking_error_rms_rad", "tracking_error_max_rad",
                  "peak_speed_rad_s", "peak_torque_nm", "duration_s")
"""The metrics a run stores in columns (filterable); the others go to ``metrics_extra``."""


def record_ends(factory: sessionmaker[Session], bus: EventBus, worker_id: str | None,
                ends: list[tuple[Claim, RunOutcome, Series | None]]) -> None:
    """Record the ends of the claims of ``worker_id`` in one transaction, then publish their
    events; an item that is no longer this worker's (recovered by another process) keeps its
    state."""
    events: list[tuple[str, dict[str, Any]]] = []
    with factory.begin() as session:
        item_ids = [c.item_id for c, _, _ in ends]
        run_ids = [c.run_id for c, _, _ in ends if c.run_id is not None]
        items = {it.id: it for it in session.scalars(
            select(QueueItem).where(QueueItem.id.in_(item_ids)))}
        runs = {r.id: r for r in session.scalars(select(Run).where(Run.id.in_(run_ids)))}
        for claim, outcome, series in ends:
            run = runs.get(claim.run_id) if claim.run_id is not None else None
            event = _record_end(worker_id, items[claim.item_id], run, claim, outcome, series)
            if event is not None:
                progress = bus.progress_event(claim.item_id, {
                    "run_id": claim.run_id, "percent": 100.0, "live": {},
                    "stage": "ended"}, final=True)
                events += [*([progress] if progress else []), ("item", event)]
    bus.publish_many(events)


def record_ends_retried(factory: sessionmaker[Session], bus: EventBus, worker_id: str | None,
                        ends: list[tuple[Claim, RunOutcome, Series | None]],
                        wait: Callable[[float], bool]) -> None:
    """:func:`record_ends`, retried: the final status must land or a restart marks the items
    interrupted; after five failures each claim ends ``failed`` on its own (``wait(s)``: pause
    before the next attempt, True once the worker stops)."""
    for attempt in range(5):
        try:
            record_ends(factory, bus, worker_id, ends)
            return
        except Exception as exc:
            log.exception("items %s: storing their end failed (attempt %d)",
                          [c.item_id for c, _, _ in ends], attempt + 1)
            ends = [(c, RunOutcome("failed", {}, f"storing the run failed: {exc}"), None)
                    for c, _, _ in ends]
            wait(0.5 * (attempt + 1))


def _record_end(worker_id: str | None, item: QueueItem, run: Run | None, claim: Claim,
                outcome: RunOutcome, series: Series | None) -> dict[str, Any] | None:
    if item.state != "running" or item.worker_id != worker_id:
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
