"""A trial's values and constraint violations from its stored runs, and the Pareto front."""

from __future__ import annotations

from collections.abc import Sequence

from vsl_lab.db.models import CampaignTrial, Run
from vsl_lab.services.campaigns.spec import CampaignSpec


class MissingMetric(Exception):
    """A metric the campaign reads is not measured by the trial's run."""


def _read(runs: Sequence[Run], metric: str, of: str) -> float:
    run = runs[1] if of == "paired" else runs[0]
    value = getattr(run, metric)
    if value is None:
        raise MissingMetric(f"run {run.id} ({run.kind}) has no {metric}")
    return float(value)


def evaluate(spec: CampaignSpec, runs: Sequence[Run]) -> tuple[list[float], list[float]]:
    """(objective values, constraint violations) of a trial's completed runs (its run, then
    its paired impact); a violation is ``metric − max`` or ``min − metric``, ≤ 0 when met."""
    values = [_read(runs, o.metric, o.of) for o in spec.objectives]
    violations = []
    for c in spec.constraints:
        v = _read(runs, c.metric, c.of)
        violations.append(v - c.max if c.max is not None else c.min - v)  # type: ignore[operator]
    return values, violations


def feasible(trial: CampaignTrial) -> bool:
    """Complete, and every constraint met."""
    return (trial.state == "complete" and trial.values is not None
            and all(v <= 0 for v in trial.constraints or []))


def front(spec: CampaignSpec, trials: Sequence[CampaignTrial]) -> list[CampaignTrial]:
    """The feasible trials no other feasible trial dominates (one objective: the best, ties
    kept), in trial order."""
    signs = [1.0 if o.direction == "minimize" else -1.0 for o in spec.objectives]
    ok = [t for t in trials if feasible(t)]
    costs = {t.number: [s * v for s, v in zip(signs, t.values or [], strict=True)] for t in ok}

    def dominates(a: list[float], b: list[float]) -> bool:
        return all(x <= y for x, y in zip(a, b, strict=True)) and a != b

    return [t for t in ok if not any(dominates(costs[o.number], costs[t.number]) for o in ok)]
