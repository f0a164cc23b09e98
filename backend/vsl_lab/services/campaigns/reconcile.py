"""Tell each trial in flight how its runs ended, once: the queue items' states are the truth.

A trial whose items all completed gets its values and constraint violations from its stored
runs; one whose item failed, was aborted or interrupted (its worker died) is ``failed`` (and
retried by the driver with a new trial); one whose item was cancelled is ``cancelled``. The
change is a conditional write (the trial must still be ``running``), so however many processes
reconcile, and however often after a restart, a trial is told exactly once.
"""

from __future__ import annotations

from sqlalchemy import select
from sqlalchemy.orm import Session, sessionmaker

from vsl_lab.db.engine import lock_table
from vsl_lab.db.models import CampaignTrial, QueueItem, Run, utcnow
from vsl_lab.services.campaigns.outcomes import MissingMetric, evaluate
from vsl_lab.services.campaigns.spec import CampaignSpec

ENDED = {"completed", "failed", "cancelled", "aborted", "interrupted"}


def _end(session: Session, spec: CampaignSpec, trial: CampaignTrial) -> bool:
    """Record how ``trial`` ended if all its items have (True: it changed)."""
    items = [session.get(QueueItem, i) for i in trial.item_ids]
    if any(it is None for it in items):
        trial.state, trial.error = "failed", "a queue item of the trial was deleted"
    elif any(it.state not in ENDED for it in items if it is not None):
        return False
    else:
        states = [it.state for it in items if it is not None]
        trial.run_ids = [it.run_id for it in items if it is not None and it.run_id is not None]
        if all(s == "completed" for s in states):
            runs = [session.get(Run, it.run_id) for it in items if it is not None]
            try:
                trial.values, trial.constraints = evaluate(spec, [r for r in runs if r])
                trial.state = "complete"
            except (MissingMetric, IndexError) as exc:
                trial.state, trial.error = "failed", str(exc)
        elif "cancelled" in states:
            trial.state, trial.error = "cancelled", "a queue item of the trial was cancelled"
        else:
            bad = next(it for it in items if it is not None and it.state != "completed")
            trial.state = "failed"
            trial.error = f"item {bad.id} {bad.state}" + (f": {bad.error}" if bad.error else "")
    trial.finished_at = utcnow()
    return True


def reconcile(factory: sessionmaker[Session], campaign_id: int, spec: CampaignSpec) -> int:
    """Record the end of every trial of the campaign whose items have all ended; returns how
    many trials changed."""
    with factory() as session:  # a read first: no write lock while every trial is in flight
        running = {t.id: t.item_ids for t in session.scalars(select(CampaignTrial).where(
            CampaignTrial.campaign_id == campaign_id, CampaignTrial.state == "running"))}
        item_ids = [i for ids in running.values() for i in ids]
        ended = set(session.scalars(select(QueueItem.id).where(
            QueueItem.id.in_(item_ids), QueueItem.state.in_(ENDED)))) if item_ids else set()
        ids = [t for t, items in running.items() if not items or set(items) & ended]
        if not ids:
            return 0
    changed = 0
    with factory.begin() as session:
        lock_table(session, CampaignTrial.__tablename__)
        for trial in session.scalars(select(CampaignTrial).where(
                CampaignTrial.id.in_(ids), CampaignTrial.state == "running")
                .order_by(CampaignTrial.number)):
            changed += _end(session, spec, trial)
    return changed
