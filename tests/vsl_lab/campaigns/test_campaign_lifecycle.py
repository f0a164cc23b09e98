"""Pause, resume and cancel: a paused campaign queues nothing new, a cancelled one cancels its
queued items; what a state does not allow is a 409 that says what to do."""

from __future__ import annotations

from fastapi.testclient import TestClient

from tests.vsl_lab.campaigns.helpers import motion_campaign, wait_campaign
from tests.vsl_lab.conftest import wait_item


def _realtime(n_trials: int, parallel: int) -> dict:
    body = motion_campaign(n_trials, 0.9, parallel)
    return {**body, "base": {**body["base"], "realtime": True}}


def test_pause_holds_new_trials_and_resume_finishes(client: TestClient) -> None:
    lab = client.app.state.lab  # type: ignore[attr-defined]
    campaign_id = client.post("/api/v1/campaigns", json=_realtime(4, 1)).json()["id"]
    view = wait_campaign(client, campaign_id, lambda v: v["proposed"] >= 1)
    r = client.post(f"/api/v1/campaigns/{campaign_id}/pause")
    assert r.status_code == 200 and r.json()["state"] == "paused"
    again = client.post(f"/api/v1/campaigns/{campaign_id}/pause")
    assert again.status_code == 409 and "resume" in again.json()["message"]
    for t in wait_campaign(client, campaign_id)["trials"]:
        for item_id in t["item_ids"]:
            wait_item(client, item_id)
    lab.campaigns.step(campaign_id)  # a round after the trials in flight ended
    paused = client.get(f"/api/v1/campaigns/{campaign_id}").json()
    assert paused["state"] == "paused"
    assert paused["counts"]["running"] == 0 and paused["proposed"] < 4
    assert paused["counts"]["complete"] == paused["proposed"]  # ended trials were told
    r = client.post(f"/api/v1/campaigns/{campaign_id}/resume")
    assert r.status_code == 200 and r.json()["state"] == "running"
    view = wait_campaign(client, campaign_id)
    assert view["state"] == "completed" and view["counts"]["complete"] == 4


def test_cancel_cancels_queued_items_and_ends_the_campaign(client: TestClient) -> None:
    client.post("/api/v1/queue/pause")  # the campaign's items stay queued
    campaign_id = client.post("/api/v1/campaigns", json=_realtime(6, 3)).json()["id"]
    view = wait_campaign(client, campaign_id, lambda v: v["counts"]["running"] == 3)
    r = client.post(f"/api/v1/campaigns/{campaign_id}/cancel")
    assert r.status_code == 200 and r.json()["state"] == "cancelled"
    item_ids = [i for t in view["trials"] for i in t["item_ids"]]
    assert [client.get(f"/api/v1/queue/items/{i}").json()["state"] for i in item_ids] == \
        ["cancelled"] * 3
    view = wait_campaign(client, campaign_id, lambda v: v["counts"]["cancelled"] == 3)
    assert view["state"] == "cancelled" and view["proposed"] == 3
    r = client.post(f"/api/v1/campaigns/{campaign_id}/resume")
    assert r.status_code == 409 and "cancelled" in r.json()["message"]
    assert client.post("/api/v1/campaigns/999/pause").status_code == 404
    client.post("/api/v1/queue/resume")
