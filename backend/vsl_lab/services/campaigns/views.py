"""A campaign as the API shows it: its state, counts, best trials (Pareto front) and history."""

from __future__ import annotations

from typing import Any

from sqlalchemy.orm import Session

from vsl_lab.db.models import Campaign, CampaignTrial
from vsl_lab.services.campaigns import store
from vsl_lab.services.campaigns.outcomes import feasible, front
from vsl_lab.services.campaigns.spec import CampaignSpec


def trial_view(trial: CampaignTrial) -> dict[str, Any]:
    return {"number": trial.number, "state": trial.state, "params": trial.params,
            "values": trial.values, "constraints": trial.constraints,
            "feasible": feasible(trial), "item_ids": trial.item_ids, "run_ids": trial.run_ids,
            "refused_field": trial.refused_field, "refused_message": trial.refused_message,
            "error": trial.error, "retry_of": trial.retry_of, "created_at": trial.created_at,
            "finished_at": trial.finished_at}


def summary(campaign: Campaign, trials: list[CampaignTrial]) -> dict[str, Any]:
    counts = {s: 0 for s in ("running", "complete", "infeasible", "failed", "cancelled")}
    for t in trials:
        counts[t.state] = counts.get(t.state, 0) + 1
    spec = CampaignSpec.model_validate(campaign.spec)
    return {"id": campaign.id, "name": campaign.name, "state": campaign.state,
            "created_by": campaign.created_by, "created_at": campaign.created_at,
            "finished_at": campaign.finished_at, "n_trials": spec.n_trials,
            "proposed": sum(t.retry_of is None for t in trials), "counts": counts}


def view(session: Session, campaign_id: int) -> dict[str, Any]:
    """Everything ``GET /campaigns/{id}`` answers."""
    campaign = store.get(session, campaign_id)
    trials = store.trials(session, campaign_id)
    spec = CampaignSpec.model_validate(campaign.spec)
    return {**summary(campaign, trials), "spec": campaign.spec,
            "best": [t.number for t in front(spec, trials)],
            "trials": [trial_view(t) for t in trials]}
