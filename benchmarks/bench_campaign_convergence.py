"""How many trials a campaign needs to find the fastest rigid impact whose HIC15 ≤ 0.01 within
1 %, per sampler and seed: the known-answer test's question (tests/vsl_lab/campaigns/
test_campaign_known_answer.py), asked of the campaign's optimiser directly (its proposals
replayed from the trials, one in flight, as the lab does), the runs' HIC15 computed by the core.

    python benchmarks/bench_campaign_convergence.py [--seeds 10] [--budget 100]

Prints, per sampler and search range, the trials each seed needed (``-`` : not within the
budget) and their median. The GP sampler needs PyTorch (the ``vsl-lab[gp]`` extra).
"""

from __future__ import annotations

import argparse
import importlib.util
import statistics
from functools import cache

from scipy.optimize import brentq

from vsl.impact import simulate_impact
from vsl_lab.db.models import CampaignTrial
from vsl_lab.services.campaigns.optimiser import propose
from vsl_lab.services.campaigns.spec import CampaignSpec
from vsl_lab.specs import ImpactSpec, to_core

BOUND = 0.01


@cache
def hic15(v: float) -> float:
    return simulate_impact(to_core(ImpactSpec(covering="rigid", impact_speed_m_s=v))
                           ).metrics.hic15


def trials_needed(sampler: str, low: float, high: float, seed: int, budget: int,
                  v_star: float) -> int | None:
    spec = CampaignSpec.model_validate({
        "base": {"kind": "impact", "covering": "rigid"}, "n_trials": budget, "seed": seed,
        "space": [{"field": "impact_speed_m_s", "low": low, "high": high}],
        "objectives": [{"metric": "impact_speed_m_s", "direction": "maximize"}],
        "constraints": [{"metric": "hic15", "max": BOUND}], "sampler": sampler})
    trials: list[CampaignTrial] = []
    for n in range(budget):
        params = propose(spec, trials, n)
        v = params["impact_speed_m_s"]
        trials.append(CampaignTrial(number=n, state="complete", params=params, values=[v],
                                    constraints=[hic15(v) - BOUND]))
        if hic15(v) <= BOUND and v >= 0.99 * v_star:
            return n + 1
    return None


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=10)
    p.add_argument("--budget", type=int, default=100)
    args = p.parse_args(argv)
    v_star = float(brentq(lambda v: hic15(v) - BOUND, 0.05, 1.0, xtol=1e-9))
    print(f"fastest rigid impact with HIC15 <= {BOUND}: {v_star:.5f} m/s (brentq)")
    cases = [("tpe", 0.2, 0.6), ("tpe", 0.05, 1.0)]
    if importlib.util.find_spec("torch") is not None:
        cases.append(("gp", 0.05, 1.0))
    for sampler, low, high in cases:
        found = [trials_needed(sampler, low, high, s, args.budget, v_star)
                 for s in range(args.seeds)]
        hits = [n for n in found if n is not None]
        print(f"{sampler:4s} [{low:g}, {high:g}] m/s: trials to 1 %, seeds 0..{args.seeds - 1}: "
              + " ".join(str(n) if n is not None else "-" for n in found)
              + f"  (median {statistics.median(hits) if hits else '-'}, "
                f"{len(hits)}/{len(found)} within {args.budget})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
