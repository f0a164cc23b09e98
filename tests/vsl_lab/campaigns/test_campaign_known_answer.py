"""A campaign whose optimum is known: the fastest rigid impact whose HIC15 stays under a bound.

The oracle is a root find (scipy's brentq) of HIC15(v) − bound over the core's impact model,
called directly (``vsl.impact.simulate_impact``), not through the lab. The campaign runs the
same question through the lab — proposals gated by the interlock, queued, run by the worker on
the simulated rig, told from the stored runs — and must find a feasible speed within 1 % below
the root within the stated number of trials. One trial in flight at a time, so the proposals
(replayed from the stored trials, seeded) are the same on every machine.
"""

from __future__ import annotations

import importlib.util
from functools import cache

import pytest
from fastapi.testclient import TestClient
from scipy.optimize import brentq

from tests.vsl_lab.campaigns.helpers import HIC_BOUND, impact_campaign, wait_campaign
from vsl.impact import ImpactExperiment, simulate_impact

TOLERANCE = 0.01


@cache
def fastest_safe_speed_m_s() -> float:
    """The root of HIC15(v) = HIC_BOUND for the rigid covering, by bisection-bracketed brentq
    on the core's model with the defaults of an impact spec."""
    def excess(v: float) -> float:
        exp = ImpactExperiment(covering="rigid", impact_speed_m_s=v)
        return simulate_impact(exp).metrics.hic15 - HIC_BOUND

    return float(brentq(excess, 0.05, 1.0, xtol=1e-7))


CASES = [
    pytest.param("tpe", 0.2, 0.6, 64, id="tpe-64-trials"),
    pytest.param("gp", 0.05, 1.0, 16, id="gp-16-trials", marks=pytest.mark.skipif(
        importlib.util.find_spec("torch") is None, reason="the gp sampler needs PyTorch")),
]


@pytest.mark.parametrize(("sampler", "low", "high", "budget"), CASES)
def test_campaign_finds_the_fastest_safe_impact(client: TestClient, sampler: str,
                                                low: float, high: float, budget: int) -> None:
    v_star = fastest_safe_speed_m_s()
    assert low < v_star < high
    r = client.post("/api/v1/campaigns", json=impact_campaign(budget, low, high, sampler))
    assert r.status_code == 201, r.text
    campaign_id = r.json()["id"]

    def found(view: dict) -> bool:
        return view["state"] != "running" or any(
            t["feasible"] and t["values"][0] >= (1 - TOLERANCE) * v_star
            for t in view["trials"])

    view = wait_campaign(client, campaign_id, found, timeout_s=600)
    client.post(f"/api/v1/campaigns/{campaign_id}/cancel")
    (best,) = [t for t in view["trials"] if t["number"] in view["best"]]
    speed = best["values"][0]
    assert best["feasible"] and best["constraints"][0] <= 0
    assert (1 - TOLERANCE) * v_star <= speed <= v_star * (1 + 1e-6), (speed, v_star)
    # every trial above the root broke the bound, every one below met it (the HIC model is
    # monotonic in speed): the constraint was read from the right runs
    for t in view["trials"]:
        if t["state"] == "complete":
            assert (t["params"]["impact_speed_m_s"] <= v_star) == t["feasible"], t
