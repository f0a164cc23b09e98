"""The optimiser's next proposal (Optuna's ask), replayed from the campaign's stored trials.

The trials in our database are the campaign's only record: each proposal asks a study built
afresh from them (Optuna's in-memory storage), with a sampler seeded by the campaign's seed and
the new trial's number. So a proposal is a pure function of the stored trials — a restarted
server, or another API process, proposes exactly what this one would — and there is no second
store (Optuna's RDB tables) to keep in step with the queue. A refused proposal is told as
infeasible (its ``interlock`` constraint 1, the objectives the worst seen), a failed or
cancelled one as FAIL, one in flight as RUNNING (TPE's constant liar keeps away from it).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from typing import Any

import optuna
from optuna.distributions import (
    BaseDistribution,
    CategoricalDistribution,
    FloatDistribution,
    IntDistribution,
)
from optuna.trial import TrialState, create_trial

from vsl_lab.db.models import CampaignTrial
from vsl_lab.services.campaigns.spec import CampaignSpec, Dimension

INTERLOCK = "interlock"
"""The constraint every trial has: 0 accepted by the interlock, 1 refused."""
STARTUP_TRIALS = 8
"""Random proposals before TPE models the results."""
_STATES = {"complete": TrialState.COMPLETE, "infeasible": TrialState.COMPLETE,
           "failed": TrialState.FAIL, "cancelled": TrialState.FAIL,
           "running": TrialState.RUNNING}

optuna.logging.set_verbosity(optuna.logging.WARNING)


def _distribution(d: Dimension) -> BaseDistribution:
    if d.type == "categorical":
        return CategoricalDistribution(list(d.choices or []))
    assert d.low is not None and d.high is not None  # spec.check
    if d.type == "int":
        return IntDistribution(int(d.low), int(d.high), log=d.log)
    return FloatDistribution(d.low, d.high, log=d.log)


def distributions(spec: CampaignSpec) -> dict[str, BaseDistribution]:
    return {d.field: _distribution(d) for d in spec.space}


def _sampler(spec: CampaignSpec, seed: int) -> optuna.samplers.BaseSampler:
    if spec.sampler == "random":
        return optuna.samplers.RandomSampler(seed=seed)
    if spec.sampler == "gp":
        return optuna.samplers.GPSampler(seed=seed, n_startup_trials=STARTUP_TRIALS,
                                         deterministic_objective=True)
    if spec.sampler == "nsga2":
        return optuna.samplers.NSGAIISampler(seed=seed, population_size=max(4, spec.parallel))
    return optuna.samplers.TPESampler(seed=seed, n_startup_trials=STARTUP_TRIALS,
                                      multivariate=True, constant_liar=True)


def _penalty(spec: CampaignSpec, trials: Sequence[CampaignTrial]) -> list[float]:
    """The worst value seen of each objective (0 before any): a refused trial's values."""
    measured = [t.values for t in trials if t.state == "complete" and t.values]
    out = []
    for i, o in enumerate(spec.objectives):
        seen = [v[i] for v in measured]
        out.append((max(seen) if o.direction == "minimize" else min(seen)) if seen else 0.0)
    return out


def _frozen(spec: CampaignSpec, trial: CampaignTrial, dists: dict[str, BaseDistribution],
            penalty: list[float]) -> optuna.trial.FrozenTrial:
    state = _STATES[trial.state]
    constraints: dict[str, float] | None = None
    values: list[float] | None = None
    if trial.state == "complete":
        values = list(trial.values or [])
        constraints = {INTERLOCK: 0.0, **{f"c{i}": float(v)
                                          for i, v in enumerate(trial.constraints or [])}}
    elif trial.state == "infeasible":
        values = penalty
        constraints = {INTERLOCK: 1.0, **{f"c{i}": 0.0 for i in range(len(spec.constraints))}}
    params = {k: v for k, v in trial.params.items() if k in dists}
    return create_trial(state=state, values=values, params=params,
                        distributions={k: dists[k] for k in params}, constraints=constraints,
                        user_attrs={"number": trial.number})


def propose(spec: CampaignSpec, trials: Sequence[CampaignTrial], number: int
            ) -> dict[str, Any]:
    """The parameters of trial ``number``, asked of a study that knows ``trials``."""
    dists = distributions(spec)
    seed = (spec.seed * 1_000_003 + number) % 2**32
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        study = optuna.create_study(
            directions=[o.direction for o in spec.objectives], sampler=_sampler(spec, seed))
        penalty = _penalty(spec, trials)
        for trial in sorted(trials, key=lambda t: t.number):
            study.add_trial(_frozen(spec, trial, dists, penalty))
        asked = study.ask(dists)
    return {k: _plain(v) for k, v in asked.params.items()}


def _plain(value: Any) -> Any:
    """A JSON-safe parameter (numpy scalars to Python's)."""
    if isinstance(value, float) and not math.isfinite(value):
        raise ValueError(f"the sampler proposed {value}")
    return value.item() if hasattr(value, "item") else value
