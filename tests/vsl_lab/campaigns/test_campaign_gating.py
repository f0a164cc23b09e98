"""Every proposal passes the interlock before it is queued: a refused one is kept as an
infeasible trial with the field and the message, and is never run."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient

from tests.vsl_lab.campaigns.helpers import assert_exact, motion_campaign, wait_campaign
from vsl.safety import SafetyModel
from vsl_lab.rig.simulated import SimulatedRig
from vsl_lab.settings import Settings

pytestmark = [pytest.mark.safety, pytest.mark.both_databases]


def _items(client: TestClient, campaign_id: int) -> list[dict]:
    items = client.get("/api/v1/queue/history", params={"limit": 500}).json()["items"]
    return [it for it in items if it.get("campaign_id") == campaign_id]


def test_refused_proposals_are_told_infeasible_and_never_queued(
        client: TestClient, settings: Settings) -> None:
    r = client.post("/api/v1/campaigns", json=motion_campaign(12, 2.5, parallel=3))
    assert r.status_code == 201, r.text
    campaign_id = r.json()["id"]
    view = wait_campaign(client, campaign_id)
    assert view["state"] == "completed"
    items = _items(client, campaign_id)
    assert_exact(view, items)
    # eq. (62) at the rig's softest stiffness: the oracle of which speeds the lab must refuse
    limit = SafetyModel().velocity_limit_rad_s(settings.hic_max, SimulatedRig().limits
                                               .k_min_n_per_m)
    trials = view["trials"]
    assert any(t["params"]["v_max_rad_s"] > limit for t in trials)  # the test tried some
    for t in trials:
        if t["params"]["v_max_rad_s"] > limit:
            assert t["state"] == "infeasible", t
        if t["state"] == "infeasible":
            assert t["item_ids"] == [] and t["run_ids"] == []
            assert t["refused_field"] == "v_max_rad_s"
            assert "v_max_rad_s" in t["refused_message"] and "limit" in t["refused_message"]
            assert not t["feasible"]
    queued = [it["spec"]["v_max_rad_s"] for it in items]
    assert queued and max(queued) <= limit
    assert len(queued) == sum(t["state"] != "infeasible" for t in trials)


def test_campaign_runs_are_filterable_by_campaign(client: TestClient) -> None:
    other = client.post("/api/v1/queue/items", json={
        "kind": "motion", "target_angle_rad": 0.5, "settle_s": 0.1, "store_series": False})
    assert other.status_code == 201
    campaign_id = client.post("/api/v1/campaigns", json=motion_campaign(3, 0.9)).json()["id"]
    view = wait_campaign(client, campaign_id)
    run_ids = sorted(i for t in view["trials"] for i in t["run_ids"])
    assert len(run_ids) == 3
    for text in (f"campaign = {campaign_id}", f"campaign_id = {campaign_id}"):
        page = client.get("/api/v1/runs", params={"filter": text, "limit": 100}).json()
        assert sorted(run["id"] for run in page["items"]) == run_ids, text
        assert all(run["campaign_id"] == campaign_id for run in page["items"])
    assert client.get("/api/v1/runs", params={"filter": "campaign = 999"}).json()["items"] == []


def test_a_campaign_over_the_gains_gates_each_proposal(client: TestClient) -> None:
    """``gains.kd`` reaches each queued spec; proposals whose loop the interlock finds unstable
    (``vsl.stability``: spectral radius ≥ 1 at either end of the stiffness range, checked here
    directly as the oracle) are refused naming ``gains``."""
    from vsl.control import ControllerGains
    from vsl.sim import MotionExperiment
    from vsl.stability import closed_loop_spectral_radius
    from vsl.stiffness import link_stiffness_from_pressure

    body = motion_campaign(8, 0.9, parallel=4)
    body["space"] = [{"field": "gains.kd", "low": 1.0, "high": 100.0, "log": True}]
    body["base"] = {**body["base"], "controller": "PDESO"}
    ends = (max(140.0, float(link_stiffness_from_pressure(0.0))), 3900.0)
    rate_hz = MotionExperiment().control_rate_hz
    r = client.post("/api/v1/campaigns", json=body)
    assert r.status_code == 201, r.text
    view = wait_campaign(client, r.json()["id"])
    items = {it["id"]: it for it in _items(client, view["id"])}
    assert_exact(view, list(items.values()))
    for t in view["trials"]:
        kd = t["params"]["gains.kd"]
        unstable = any(closed_loop_spectral_radius("PDESO", k, rate_hz, ControllerGains(kd=kd))
                       >= 1.0 for k in ends)
        if unstable:
            assert t["state"] == "infeasible" and t["refused_field"] == "gains", t
        if t["state"] != "infeasible":
            assert items[t["item_ids"][0]]["spec"]["gains"]["kd"] == kd
    assert any(t["state"] == "complete" for t in view["trials"])
    assert any(t["state"] == "infeasible" for t in view["trials"])
    bad = client.post("/api/v1/campaigns", json={**body, "space": [
        {"field": "gains.colour", "low": 1, "high": 2}]})
    assert bad.status_code == 422 and "gains.kd" in bad.json()["message"]
