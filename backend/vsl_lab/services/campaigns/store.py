"""Campaigns as records: create, read, list, and pause, resume or cancel, each one
transaction with its audit row."""

from __future__ import annotations

from sqlalchemy import select, update
from sqlalchemy.orm import Session, sessionmaker

from vsl_lab.db.engine import lock_table
from vsl_lab.db.models import Campaign, CampaignTrial, QueueItem, utcnow
from vsl_lab.errors import Conflict, NotFound
from vsl_lab.services import audit, queue
from vsl_lab.services.campaigns.spec import CampaignSpec, check
from vsl_lab.services.events import EventBus

ACTIONS = {"pause": ("running", "paused"), "resume": ("paused", "running"),
           "cancel": (None, "cancelled")}
"""Each action: the state it needs (None: running or paused) and the state it leaves."""


def create(factory: sessionmaker[Session], bus: EventBus, spec: CampaignSpec, actor: str
           ) -> int:
    """Check and store a campaign (``running``: the driver's next round proposes); its id."""
    check(spec)
    with factory.begin() as session:
        campaign = Campaign(name=spec.name, state="running", spec=spec.model_dump(mode="json"),
                            created_by=actor)
        session.add(campaign)
        session.flush()
        audit.record(session, actor, "campaign_create", str(campaign.id), name=spec.name,
                     n_trials=spec.n_trials)
        campaign_id = int(campaign.id)
    bus.publish("campaign", {"campaign_id": campaign_id})
    return campaign_id


def get(session: Session, campaign_id: int) -> Campaign:
    campaign = session.get(Campaign, campaign_id)
    if campaign is None:
        raise NotFound(f"no campaign with id {campaign_id}")
    return campaign


def trials(session: Session, campaign_id: int) -> list[CampaignTrial]:
    return list(session.scalars(select(CampaignTrial).where(
        CampaignTrial.campaign_id == campaign_id).order_by(CampaignTrial.number)))


def listing(session: Session, limit: int, before_id: int | None) -> list[Campaign]:
    q = select(Campaign)
    if before_id is not None:
        q = q.where(Campaign.id < before_id)
    return list(session.scalars(q.order_by(Campaign.id.desc()).limit(limit)))


def act(factory: sessionmaker[Session], bus: EventBus, campaign_id: int, action: str,
        actor: str) -> None:
    """Pause, resume or cancel. A pause queues no new trial (those in flight run on and are
    told); a cancel also cancels the campaign's queued items (running ones end as they do)."""
    need, to = ACTIONS[action]
    with factory.begin() as session:
        lock_table(session, QueueItem.__tablename__)
        campaign = get(session, campaign_id)
        if (need is not None and campaign.state != need) or \
                (need is None and campaign.state not in ("running", "paused")):
            raise Conflict(f"campaign {campaign_id} is {campaign.state}; only a "
                           f"{need or 'running or paused'} campaign can be {to}"
                           + (f" (resume it with POST /campaigns/{campaign_id}/resume)"
                              if campaign.state == "paused" and action == "pause" else ""))
        campaign.state = to
        if action == "cancel":
            campaign.finished_at = utcnow()
            ids = list(session.scalars(select(QueueItem.id).where(
                QueueItem.campaign_id == campaign_id, QueueItem.state == "queued")))
            if ids:
                session.execute(update(QueueItem).where(QueueItem.id.in_(ids))
                                .values(state="cancelled", position=None, finished_at=utcnow())
                                .execution_options(synchronize_session=False))
                queue.items_ended(session, list(session.scalars(
                    select(QueueItem).where(QueueItem.id.in_(ids))
                    .execution_options(populate_existing=True))))
                queue.renumber(session)
        audit.record(session, actor, f"campaign_{action}", str(campaign_id))
    bus.publish("campaign", {"campaign_id": campaign_id, "state": to})
