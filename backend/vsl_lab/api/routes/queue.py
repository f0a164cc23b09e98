"""Queue: submit (one or a batch), list, get, cancel, move, resubmit, pause, resume, abort,
clear, history."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Body, Query, status
from fastapi.responses import JSONResponse
from sqlalchemy.orm import Session

from vsl_lab.api.deps import ExpensiveViewer, Id, LabDep, Operator, SessionDep, Viewer
from vsl_lab.db.models import QueueItem
from vsl_lab.errors import Conflict
from vsl_lab.schemas import (
    Message,
    MovePosition,
    PendingBatchPublic,
    QueueItemList,
    QueueItemPublic,
    QueueState,
)
from vsl_lab.services import audit, pending_batches, queue, rig_control
from vsl_lab.services.validation import check_submission_size
from vsl_lab.specs import BatchSpec, ExperimentSpec

router = APIRouter(prefix="/queue", tags=["queue"])
POOL_MIN_SPECS = 16
"""A submission of at least this many specs predicts them on the lab's process pool (fewer
are quicker in the request's thread than the pool's start and round trips)."""


def _public(item: QueueItem, offset: int) -> QueueItemPublic:
    """The item as the API shows it: ``position`` is its place in the queue, 1 = next."""
    return QueueItemPublic.model_validate(item).model_copy(
        update={"position": queue.place(item, offset)})


def _one(session: Session, item: QueueItem) -> QueueItemPublic:
    return _public(item, queue.offset(session))


def _submit(lab: LabDep, who: Operator, specs: list, batch: bool) -> list[QueueItemPublic]:
    check_submission_size(specs, lab.run_bounds)
    pool = lab.interlock_executor() if len(specs) >= POOL_MIN_SPECS else None
    items = queue.submit(lab.factory, lab.bus, specs, who.name, lab.rig.limits,
                         lab.settings.hic_max, batch=batch, bounds=lab.run_bounds,
                         executor=pool, model=lab.models())
    if lab.worker is not None:  # other workers find it within their poll (0.25 s)
        lab.worker.notify()
    with lab.factory() as session:
        k = queue.offset(session)
    return [_public(it, k) for it in items]


@router.post("/items", response_model=QueueItemPublic, status_code=status.HTTP_201_CREATED)
def submit_item(spec: ExperimentSpec, lab: LabDep, who: Operator) -> QueueItemPublic:
    return _submit(lab, who, [spec], batch=False)[0]


@router.post("/batch", response_model=QueueItemList, status_code=status.HTTP_201_CREATED,
             responses={202: {"model": PendingBatchPublic, "description": (
                 "more than VSL_LAB_BATCH_CHECK_INLINE_MAX items: accepted, checked in the "
                 "background; follow GET /queue/batches/{id}")}})
def submit_batch(batch: BatchSpec, lab: LabDep, who: Operator) -> QueueItemList | JSONResponse:
    if len(batch.items) > lab.settings.max_batch:
        from vsl_lab.errors import Invalid

        raise Invalid(f"a batch may hold at most {lab.settings.max_batch} items, "
                      f"got {len(batch.items)}", [{"path": "items", "message": "fewer items"}])
    if len(batch.items) > lab.settings.batch_check_inline_max:
        check_submission_size(list(batch.items), lab.run_bounds)
        batch_id = pending_batches.start(lab.batch_checks, list(batch.items), who.name)
        with lab.factory() as session:
            body = PendingBatchPublic.model_validate(pending_batches.get(session, batch_id))
        return JSONResponse(body.model_dump(mode="json"), status.HTTP_202_ACCEPTED,
                            headers={"Location": f"batches/{batch_id}"})
    items = _submit(lab, who, list(batch.items), batch=True)
    return QueueItemList(items=items, count=len(items))


@router.get("/batches/{batch_id}", response_model=PendingBatchPublic)
def get_batch(batch_id: str, session: SessionDep, _: Viewer) -> PendingBatchPublic:
    """A pending batch: its state, checked / total, refused items and queued item ids."""
    return PendingBatchPublic.model_validate(pending_batches.get(session, batch_id))


@router.get("/items", response_model=QueueItemList)
def list_items(session: SessionDep, _: Viewer) -> QueueItemList:
    active = queue.active(session)
    k = queue.offset_of(active)  # from the same rows: one moment of the queue
    items = [_public(it, k) for it in active]
    return QueueItemList(items=items, count=len(items), paused=queue.is_paused(session),
                         queued=sum(1 for it in active if it.state == "queued"),
                         running_item_ids=[it.id for it in active if it.state == "running"])


@router.get("/items/{item_id}", response_model=QueueItemPublic)
def get_item(item_id: Id, session: SessionDep, _: Viewer) -> QueueItemPublic:
    return _one(session, queue.get(session, item_id))


@router.post("/items/{item_id}/cancel", response_model=QueueItemPublic)
def cancel_item(item_id: Id, lab: LabDep, who: Operator) -> QueueItemPublic:
    return _public(queue.cancel(lab.factory, lab.bus, item_id, who.name), 0)


@router.post("/items/{item_id}/move", response_model=QueueItemPublic)
def move_item(item_id: Id, body: MovePosition, lab: LabDep, who: Operator) -> QueueItemPublic:
    """Move a queued item to ``position`` (1 = next; up or down; past the end = last)."""
    return _public(queue.move(lab.factory, lab.bus, item_id, body.position, who.name), 0)


@router.post("/items/{item_id}/resubmit", response_model=QueueItemPublic,
             status_code=status.HTTP_201_CREATED)
def resubmit_item(item_id: Id, lab: LabDep, who: Operator,
                  spec: Annotated[ExperimentSpec | None, Body(
                      description="An edited spec; without a body the item's own spec")] = None,
                  ) -> QueueItemPublic:
    """Queue a new item with this item's spec (any state), or with an edited one: checked by
    the interlock as any submission (422 naming the field), appended at the end."""
    if spec is not None:
        check_submission_size([spec], lab.run_bounds)
    item = queue.resubmit(lab.factory, lab.bus, item_id, spec, who.name, lab.rig.limits,
                          lab.settings.hic_max, bounds=lab.run_bounds, model=lab.models())
    if lab.worker is not None:
        lab.worker.notify()
    with lab.factory() as session:
        return _one(session, item)


@router.get("", response_model=QueueState)
def queue_state(lab: LabDep, session: SessionDep, _: Viewer) -> QueueState:
    items = queue.active(session)
    queued = sum(1 for it in items if it.state == "queued")
    running = [it.id for it in items if it.state == "running"]
    return QueueState(paused=queue.is_paused(session),
                      running_item_id=running[0] if running else None, queued=queued)


@router.post("/pause", response_model=Message)
def pause(lab: LabDep, who: Operator) -> Message:
    queue.set_paused(lab.factory, lab.bus, True, who.name)
    return Message(message="paused: the running item finishes, nothing new starts")


@router.post("/resume", response_model=Message)
def resume(lab: LabDep, who: Operator) -> Message:
    rig_control.resume(lab, who.name)
    return Message(message="resumed")


@router.post("/abort", response_model=Message)
def abort(lab: LabDep, who: Operator) -> Message:
    """Stop every running item (one per busy worker, whichever process runs it) with a
    jerk-limited stop; each run is kept as ``aborted``. A worker in another process that does
    not acknowledge within 1 s (hung, say) is named in the message: it stops its item when it
    answers again, and the e-stop is the way to stop the rig now."""
    ids, late = rig_control.abort_with_notes(lab, who.name)
    if not ids:
        raise Conflict("nothing is running")
    with lab.factory.begin() as session:
        audit.record(session, who.name, "abort", ",".join(map(str, ids)))
    shown = f"item{'s' if len(ids) > 1 else ''} {', '.join(map(str, ids))}"
    if late:
        return Message(message=f"asked {shown} to stop with a jerk-limited stop, but "
                               + "; ".join(late))
    return Message(message=f"stopping {shown} with a jerk-limited stop")


@router.post("/clear", response_model=Message)
def clear(lab: LabDep, who: Operator) -> Message:
    n = queue.clear(lab.factory, lab.bus, who.name)
    return Message(message=f"cancelled {n} queued item(s)")


@router.get("/history", response_model=QueueItemList)
def history(session: SessionDep, _: ExpensiveViewer, limit: int = Query(50, ge=1, le=1000),
            before_id: int | None = Query(None, ge=1, le=2**62)) -> QueueItemList:
    items = [_public(it, 0) for it in queue.history(session, limit, before_id)]
    return QueueItemList(items=items, count=len(items))
