"""Shared by the campaign tests: specs, and waiting for a campaign's state."""

from __future__ import annotations

from typing import Any

import httpx
from fastapi.testclient import TestClient

from tests.waiting import wait_for

HIC_BOUND = 0.01
"""The known-answer campaign's bound on HIC15 (the lab's default HIC_max)."""


def impact_campaign(n_trials: int, low: float, high: float, sampler: str = "tpe",
                    parallel: int = 1, seed: int = 0) -> dict[str, Any]:
    """The fastest rigid impact whose HIC15 stays ≤ HIC_BOUND."""
    return {"name": "fastest safe impact", "base": {"kind": "impact", "covering": "rigid",
                                                    "store_series": False},
            "space": [{"field": "impact_speed_m_s", "low": low, "high": high}],
            "objectives": [{"metric": "impact_speed_m_s", "direction": "maximize"}],
            "constraints": [{"metric": "hic15", "max": HIC_BOUND}],
            "n_trials": n_trials, "parallel": parallel, "sampler": sampler, "seed": seed}


def motion_campaign(n_trials: int, v_high: float, parallel: int = 2) -> dict[str, Any]:
    """A short motion over v_max_rad_s up to ``v_high`` (the interlock refuses above about
    1.04 rad/s, eq. 62 at HIC_max = 0.01)."""
    return {"name": "vmax", "base": {"kind": "motion", "target_angle_rad": 0.5,
                                     "settle_s": 0.1, "store_series": False},
            "space": [{"field": "v_max_rad_s", "low": 0.3, "high": v_high}],
            "objectives": [{"metric": "tip_deflection_rms_mm"},
                           {"metric": "duration_s"}],
            "n_trials": n_trials, "parallel": parallel, "sampler": "random"}


def wait_campaign(client: TestClient | httpx.Client, campaign_id: int,
                  done: Any = None, timeout_s: float = 300.0) -> dict[str, Any]:
    """The campaign once ``done(view)`` holds (default: it left ``running``)."""
    done = done or (lambda v: v["state"] != "running")
    view: dict[str, Any] = {}

    def finished() -> dict[str, Any] | None:
        r = client.get(f"/api/v1/campaigns/{campaign_id}")
        if r.status_code == 200:
            view.update(r.json())
            return view if done(view) else None
        return None

    try:
        return wait_for(finished, timeout_s, f"campaign {campaign_id}'s end", 0.1)
    except AssertionError:  # say where it stands
        raise AssertionError(f"campaign {campaign_id} not done in {timeout_s} s: "
                             f"{ {k: view.get(k) for k in ('state', 'counts', 'proposed')} }"
                             ) from None


def assert_exact(view: dict[str, Any], items: list[dict[str, Any]]) -> None:
    """Every trial numbered once, every campaign item in exactly one trial, the budget's
    proposals made once each, nothing in flight."""
    trials = view["trials"]
    assert [t["number"] for t in trials] == list(range(len(trials)))
    assert sum(t["retry_of"] is None for t in trials) == view["n_trials"] == view["proposed"]
    owned = [i for t in trials for i in t["item_ids"]]
    assert len(owned) == len(set(owned))
    assert sorted(owned) == sorted(it["id"] for it in items)
    assert not [t for t in trials if t["state"] == "running"]
    for t in trials:
        if t["state"] == "complete":
            assert t["values"] is not None and len(t["run_ids"]) == len(t["item_ids"])


TRADEOFF_V_MAX = 0.9
"""Both links' motions cruise at this VC [rad/s]: equal motion time, so ψ and HIC trade."""


def tradeoff_campaign(link: str, n_trials: int, parallel: int = 3) -> dict[str, Any]:
    """ψ of the paper's motion test against the HIC15 of its paired impact (foam covering, at
    the cruise tip speed): CSL over its constant K, VSL (eq. 88, K_max = 3900 N/m) over the
    K_min it cruises at."""
    field = "k_constant_n_per_m" if link == "CSL" else "k_min_n_per_m"
    return {"name": f"{link}: psi vs HIC", "base": {
        "kind": "motion", "stiffness_mode": "constant" if link == "CSL" else "scheduled",
        "v_max_rad_s": TRADEOFF_V_MAX, "settle_s": 0.2, "store_series": False},
        "paired_impact": {"kind": "impact", "covering": "foam", "store_series": False},
        "space": [{"field": field, "low": 140.0, "high": 3800.0, "log": True}],
        "objectives": [{"metric": "tip_deflection_rms_mm"},
                       {"metric": "hic15", "of": "paired"}],
        "n_trials": n_trials, "parallel": parallel, "sampler": "tpe"}
