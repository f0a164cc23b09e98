"""The worker's handler of experiments: the pipeline (``services.execution``) on the worker's
rig, the samples stored as they arrive (:class:`~vsl_lab.services.run_sink.DbRunSink`), and a
notice while the simulator compiles."""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from sqlalchemy import select, update
from sqlalchemy.orm import Session, sessionmaker

from vsl_lab.db.models import Run
from vsl_lab.rig.base import Rig, RunOutcome, RunSink, SpeedLimit
from vsl_lab.services.claims import Claim
from vsl_lab.services.execution.context import JobContext, RunContext
from vsl_lab.services.execution.pipeline import BEFORE_START, run_item
from vsl_lab.services.execution.policy import SafetyPolicy
from vsl_lab.services.run_sink import DbRunSink, SampleObserver, StorageFailed
from vsl_lab.services.validation import ActiveModel

log = logging.getLogger(__name__)
COMPILING_AFTER_S = 0.5
"""The first item of a kind in a process: if no progress came this long after it started, a
progress event says the simulator is being compiled (numba, once per process and kind)."""
COMPILING_MESSAGE = ("compiling the simulator (first run of this kind since the worker "
                     "started; up to a minute after an update, then cached)")


@dataclass
class RigRunner:
    """What the handler of experiments uses: the rig, the safety policy, where the active
    calibration is read, the job's context (database, bus, store), and the sample observer."""

    rig: Rig
    policy: SafetyPolicy
    models: Callable[[], ActiveModel]
    job: JobContext
    chunk_seconds: float = 0.25
    observer: SampleObserver | None = None
    warm_kinds: set[str] = field(default_factory=set)
    """The kinds this process has run (their simulator is compiled)."""

    def context(self) -> RunContext:
        """The context of an item starting now (the active model read once)."""
        return RunContext(self.policy.at(self.rig.limits), self.models(), self.chunk_seconds)


@dataclass
class _OnRig:
    """The executor of the worker's own rig: the simulated one runs the item's model."""

    rig: Rig

    def run(self, spec: Any, sink: RunSink, aborted: Callable[[], bool], limit: SpeedLimit,
            model: ActiveModel) -> RunOutcome:
        pin = getattr(self.rig, "pin_model", None)
        if pin is not None:
            pin(model.model)
        try:
            return self.rig.run(spec, sink, aborted, limit)
        finally:
            if pin is not None:
                pin(None, pinned=False)


@dataclass
class _IntoDatabase:
    """The recorder of the worker: samples stored as they arrive, sealed at the end."""

    runner: RigRunner
    claim: Claim
    started: Callable[[], object]

    def open(self) -> RunSink:
        job = self.runner.job
        assert self.claim.run_id is not None
        return DbRunSink(job.factory, job.bus, self.claim.item_id, self.claim.run_id,
                         self.runner.observer, self.runner.chunk_seconds, store=job.store,
                         on_progress=self.started)

    def seal(self, sink: RunSink, outcome: RunOutcome) -> RunOutcome:
        assert isinstance(sink, DbRunSink)
        try:
            sink.flush()
        except Exception as exc:
            log.exception("run %s: the last samples could not be stored", self.claim.run_id)
            return RunOutcome("failed", outcome.metrics, str(exc) if isinstance(
                exc, StorageFailed) else f"storing samples failed: {exc}")
        return outcome


def run_on_rig(runner: RigRunner, claim: Claim) -> RunOutcome:
    """The handler of experiments: the pipeline on the worker's rig."""
    assert claim.run_id is not None
    context = runner.context()
    _record_calibration(runner.job.factory, claim.run_id, context.model.calibration_id)
    compiling = _compiling_notice(runner, claim)
    try:
        end = run_item(context, claim.spec, _OnRig(runner.rig),
                       _IntoDatabase(runner, claim, compiling.cancel), lambda: claim.aborted)
    finally:
        compiling.cancel()
    outcome = end.outcome
    if end.ran:
        runner.warm_kinds.add(claim.kind)
    if outcome.status == "aborted" and claim.abort_reason and outcome.error and \
            outcome.error.startswith("aborted"):
        outcome.error = (claim.abort_reason if outcome.error != BEFORE_START
                         else f"{claim.abort_reason} (before it started)")
    return outcome


def _record_calibration(factory: sessionmaker[Session], run_id: int,
                        calibration_id: int | None) -> None:
    """The run records the calibration it is checked and run with (an activation between
    its claim and its start changes it)."""
    with factory() as session:  # a read; the write only if it changed (rare)
        recorded = session.scalar(select(Run.calibration_id).where(Run.id == run_id))
    if recorded != calibration_id:
        with factory.begin() as session:
            session.execute(update(Run).where(Run.id == run_id)
                            .values(calibration_id=calibration_id))


def _compiling_notice(runner: RigRunner, claim: Claim) -> threading.Timer:
    """A timer that, unless cancelled by the run's first progress, publishes that the
    simulator is compiling (the first item of each kind in this process only)."""
    def notice() -> None:
        try:
            runner.job.bus.progress(claim.item_id, {
                "run_id": claim.run_id, "percent": 0.0, "live": {}, "stage": "compiling",
                "message": COMPILING_MESSAGE}, final=True)
        except Exception:
            log.exception("could not publish the compiling notice")

    timer = threading.Timer(COMPILING_AFTER_S, notice)
    timer.daemon = True
    if claim.kind not in runner.warm_kinds:
        timer.start()
    return timer
