"""Deleting runs: by ids or by a filter (the selection of ``POST /runs/tags``), all or none.

A run that is recording, one a calibration was fitted or scored on, and one a campaign's trial
measured are never deleted: the request is refused whole (409, naming them). The rows go in
one audited transaction (a queue item keeps its history, its ``run_id`` set to NULL); the
runs' series files are removed after the commit, and a file that cannot be removed is logged,
not an error (``series_sweep`` removes files without a run row anyway).
"""

from __future__ import annotations

import logging

from sqlalchemy import delete, select, update
from sqlalchemy.orm import Session, sessionmaker

from vsl_lab.db.models import Calibration, QueueItem, Run
from vsl_lab.errors import Conflict, Invalid, NotFound
from vsl_lab.services import audit
from vsl_lab.services.artifacts import SeriesStore
from vsl_lab.services.runs import selection

log = logging.getLogger(__name__)

DELETE_MAX = 10_000
"""Most runs one request deletes."""


def delete_runs(factory: sessionmaker[Session], store: SeriesStore, ids: list[int] | None,
                filter_text: str | None, actor: str) -> list[int]:
    """Delete the runs of ``ids`` (each must exist) or every run ``filter_text`` matches;
    the ids deleted, ascending."""
    cond = selection(ids, filter_text)
    with factory.begin() as session:
        query = select(Run.id, Run.kind).order_by(Run.id)
        if cond is not None:
            query = query.where(cond)
        found = [(int(i), str(k)) for i, k in session.execute(query.limit(DELETE_MAX + 1))]
        if len(found) > DELETE_MAX:
            raise Invalid(f"the filter matches more than {DELETE_MAX} runs; one request "
                          f"deletes at most {DELETE_MAX}: narrow the filter",
                          [{"path": "filter" if ids is None else "ids",
                            "message": f"at most {DELETE_MAX} runs"}])
        chosen = [i for i, _ in found]
        if ids is not None and (missing := sorted(set(ids) - set(chosen))):
            raise NotFound(f"no run {', '.join(map(str, missing[:20]))}: nothing was deleted",
                           [{"path": "ids", "message": "existing run ids"}])
        if chosen:
            _refuse_used(session, chosen)
            session.execute(update(QueueItem).where(QueueItem.run_id.in_(chosen))
                            .values(run_id=None))
            session.execute(delete(Run).where(Run.id.in_(chosen)))
        audit.record(session, actor, "delete_runs", filter_text if ids is None else
                     f"{len(chosen)} ids", count=len(chosen), filter=filter_text, ids=chosen)
    for run_id, kind in found:
        try:
            store.delete_run(kind, run_id)
        except Exception:  # the orphan sweep removes it later
            log.exception("run %d deleted, but its series files were not removed", run_id)
    return chosen


def delete_one(factory: sessionmaker[Session], store: SeriesStore, run_id: int,
               actor: str) -> None:
    delete_runs(factory, store, [run_id], None, actor)


def _refuse_used(session: Session, chosen: list[int]) -> None:
    """409 if a chosen run is recording, or a calibration or campaign rests on it."""
    wanted = set(chosen)
    running = sorted(
        {int(i) for i in session.scalars(select(Run.id).where(
            Run.id.in_(chosen), Run.status == "running"))}
        | {int(i) for i in session.scalars(select(QueueItem.run_id).where(
            QueueItem.run_id.in_(chosen), QueueItem.state == "running")) if i is not None})
    if running:
        raise Conflict(f"run(s) {_ids(running)} are recording: wait until they end (or abort "
                       "them); nothing was deleted", [{"path": "ids",
                                                       "message": "runs that ended"}])
    calibrations = sorted(
        int(cid) for cid, used, held in session.execute(
            select(Calibration.id, Calibration.run_ids, Calibration.holdout_run_ids))
        if wanted & set(used or []) or wanted & set(held or []))
    if calibrations:
        raise Conflict(f"calibration(s) {_ids(calibrations)} were fitted or scored on some of "
                       "these runs and keep them as evidence; leave those runs out; nothing "
                       "was deleted", [{"path": "ids", "message": "runs no calibration uses"}])
    campaigns = sorted({int(c) for c in session.scalars(select(Run.campaign_id).where(
        Run.id.in_(chosen), Run.campaign_id.is_not(None))) if c is not None})
    if campaigns:
        raise Conflict(f"campaign(s) {_ids(campaigns)} measured their trials on some of these "
                       "runs and keep them as evidence; leave those runs out (e.g. "
                       "campaign_id = null); nothing was deleted",
                       [{"path": "ids", "message": "runs no campaign measured"}])


def _ids(ids: list[int]) -> str:
    return ", ".join(map(str, ids[:20])) + (f" and {len(ids) - 20} more" if len(ids) > 20
                                            else "")
