"""The worker's handler of experiments: the interlock's check at start, then the rig, the
samples stored as they arrive (:class:`~vsl_lab.services.run_sink.DbRunSink`), and a notice
while the simulator compiles."""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from pydantic import TypeAdapter
from sqlalchemy import select, update
from sqlalchemy.orm import Session, sessionmaker

from vsl_lab.db.models import Run
from vsl_lab.errors import Invalid
from vsl_lab.rig.base import RunOutcome
from vsl_lab.services.claims import Claim
from vsl_lab.services.run_sink import DbRunSink, StorageFailed
from vsl_lab.services.validation import active_model, check_spec, speed_limit_for
from vsl_lab.specs import ExperimentSpec

if TYPE_CHECKING:
    from vsl_lab.services.worker import Worker

log = logging.getLogger(__name__)
SPEC: TypeAdapter[Any] = TypeAdapter(ExperimentSpec)
COMPILING_AFTER_S = 0.5
"""The first item of a kind in a process: if no progress came this long after it started, a
progress event says the simulator is being compiled (numba, once per process and kind)."""
COMPILING_MESSAGE = ("compiling the simulator (first run of this kind since the worker "
                     "started; up to a minute after an update, then cached)")


def run_on_rig(worker: Worker, claim: Claim) -> RunOutcome:
    """The handler of experiments: the interlock's check at start, then the rig."""
    assert claim.run_id is not None
    spec = SPEC.validate_python(claim.spec)
    compiling = _compiling_notice(worker, claim)
    try:
        outcome, sink = _check_and_run(worker, claim, spec, compiling.cancel)
    finally:
        compiling.cancel()
    if sink is None:
        return outcome
    worker.warm_kinds.add(claim.kind)
    try:
        sink.flush()
    except Exception as exc:
        log.exception("run %s: the last samples could not be stored", claim.run_id)
        outcome = RunOutcome("failed", outcome.metrics, str(exc) if isinstance(
            exc, StorageFailed) else f"storing samples failed: {exc}")
    if outcome.status == "aborted" and claim.abort_reason and outcome.error and \
            outcome.error.startswith("aborted"):
        outcome.error = (claim.abort_reason if outcome.error != "aborted before it started"
                         else f"{claim.abort_reason} (before it started)")
    return outcome


def _check_and_run(worker: Worker, claim: Claim, spec: Any, started: Callable[[], object]
                   ) -> tuple[RunOutcome, DbRunSink | None]:
    """The interlock's check at start, then the rig (``started`` at its first progress);
    the sink is None when the item was refused before the rig was asked."""
    assert claim.run_id is not None
    rig = worker.rig
    model = active_model()  # read once: the check, the limit, the plant and the record agree
    _record_calibration(worker.factory, claim.run_id, model.calibration_id)
    try:  # defence in depth: the queue may be older than the rules
        check_spec(spec, rig.limits, worker.hic_max, bounds=worker.bounds, model=model)
    except Invalid as exc:
        return RunOutcome("failed", {}, "refused at start by the safety interlock: "
                          f"{exc.message}"), None
    sink = DbRunSink(worker.factory, worker.bus, claim.item_id, claim.run_id, worker.observer,
                     worker.chunk_seconds, on_progress=started)
    try:
        limit = speed_limit_for(spec, rig.limits, worker.hic_max, worker.speed_margin,
                                model=model)
        if claim.aborted:  # aborted (or e-stopped) between its claim and here
            return RunOutcome("aborted", {}, "aborted before it started"), sink
        pin = getattr(rig, "pin_model", None)  # the simulated rig runs this model
        if pin is not None:
            pin(model.model)
        try:
            return rig.run(spec, sink, lambda: claim.aborted, limit), sink
        finally:
            if pin is not None:
                pin(None, pinned=False)
    except StorageFailed as exc:  # the sink could not store a chunk: the run ends here
        log.error("run %s: %s", claim.run_id, exc)
        return RunOutcome("failed", {}, str(exc)), sink
    except Exception as exc:
        log.exception("run %s failed", claim.run_id)
        return RunOutcome("failed", {}, f"{type(exc).__name__}: {exc}"), sink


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


def _compiling_notice(worker: Worker, claim: Claim) -> threading.Timer:
    """A timer that, unless cancelled by the run's first progress, publishes that the
    simulator is compiling (the first item of each kind in this process only)."""
    def notice() -> None:
        try:
            worker.bus.progress(claim.item_id, {
                "run_id": claim.run_id, "percent": 0.0, "live": {}, "stage": "compiling",
                "message": COMPILING_MESSAGE}, final=True)
        except Exception:
            log.exception("could not publish the compiling notice")

    timer = threading.Timer(COMPILING_AFTER_S, notice)
    timer.daemon = True
    if claim.kind not in worker.warm_kinds:
        timer.start()
    return timer
