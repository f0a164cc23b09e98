"""Campaigns: create an optimisation over a spec's fields, follow it, pause, resume, cancel."""

from __future__ import annotations

from datetime import datetime
from typing import Any, Literal

from fastapi import APIRouter, Query, status
from pydantic import BaseModel, Field

from vsl_lab.api.deps import Id, LabDep, Operator, SessionDep, Viewer
from vsl_lab.services.campaigns import store, views
from vsl_lab.services.campaigns.spec import CampaignSpec

router = APIRouter(prefix="/campaigns", tags=["campaigns"])


class TrialPublic(BaseModel):
    number: int = Field(description="the optimiser's trial number, 0, 1, …")
    state: str = Field(description="running, complete, infeasible (refused by the "
                                   "interlock: never run), failed or cancelled")
    params: dict[str, Any]
    values: list[float] | None = Field(description="the objectives', in the campaign's order")
    constraints: list[float] | None = Field(description=(
        "each constraint's violation (metric − max, or min − metric): ≤ 0 when met"))
    feasible: bool = Field(description="complete and every constraint met")
    item_ids: list[int] = Field(description="its queue items: the run, then a paired impact")
    run_ids: list[int]
    refused_field: str | None = Field(description="the field the interlock refused")
    refused_message: str | None
    error: str | None = Field(description="why it failed (its item's end)")
    retry_of: int | None = Field(description="the failed trial it runs again")
    created_at: datetime
    finished_at: datetime | None


class CampaignSummary(BaseModel):
    id: int
    name: str
    state: Literal["running", "paused", "completed", "cancelled"]
    created_by: str
    created_at: datetime
    finished_at: datetime | None
    n_trials: int = Field(description="the trial budget")
    proposed: int = Field(description="proposals so far (retries not counted)")
    counts: dict[str, int] = Field(description="trials by state")


class CampaignPublic(CampaignSummary):
    spec: dict[str, Any]
    best: list[int] = Field(description=(
        "the best feasible trials' numbers: the best (one objective) or the Pareto front"))
    trials: list[TrialPublic] = Field(description="every trial, in order (the history)")


class CampaignList(BaseModel):
    count: int
    items: list[CampaignSummary]


@router.post("", response_model=CampaignPublic, status_code=status.HTTP_201_CREATED)
def create(spec: CampaignSpec, lab: LabDep, who: Operator) -> CampaignPublic:
    """Start a campaign: the lab proposes its trials from the next round on (about 0.5 s)."""
    campaign_id = store.create(lab.factory, lab.bus, spec, who.name)
    with lab.factory() as session:
        return CampaignPublic.model_validate(views.view(session, campaign_id))


@router.get("", response_model=CampaignList)
def list_campaigns(session: SessionDep, _: Viewer, limit: int = Query(50, ge=1, le=500),
                   before_id: int | None = Query(None, ge=1, le=2**62)) -> CampaignList:
    rows = store.listing(session, limit, before_id)
    items = [CampaignSummary.model_validate(views.summary(c, store.trials(session, c.id)))
             for c in rows]
    return CampaignList(count=len(items), items=items)


@router.get("/{campaign_id}", response_model=CampaignPublic)
def get_campaign(campaign_id: Id, session: SessionDep, _: Viewer) -> CampaignPublic:
    return CampaignPublic.model_validate(views.view(session, campaign_id))


def _act(campaign_id: int, lab: LabDep, who: Operator, action: str) -> CampaignPublic:
    store.act(lab.factory, lab.bus, campaign_id, action, who.name)
    with lab.factory() as session:
        return CampaignPublic.model_validate(views.view(session, campaign_id))


@router.post("/{campaign_id}/pause", response_model=CampaignPublic)
def pause(campaign_id: Id, lab: LabDep, who: Operator) -> CampaignPublic:
    """Queue no new trial; those in flight run on and are told."""
    return _act(campaign_id, lab, who, "pause")


@router.post("/{campaign_id}/resume", response_model=CampaignPublic)
def resume(campaign_id: Id, lab: LabDep, who: Operator) -> CampaignPublic:
    return _act(campaign_id, lab, who, "resume")


@router.post("/{campaign_id}/cancel", response_model=CampaignPublic)
def cancel(campaign_id: Id, lab: LabDep, who: Operator) -> CampaignPublic:
    """End the campaign: its queued items are cancelled, its running ones end as they do."""
    return _act(campaign_id, lab, who, "cancel")
