"""A campaign survives a hard kill of its server (API, driver and worker in one process) and
goes on without repeating or losing a trial: a trial whose run was killed is failed once and
run again as a new trial with the same parameters, never counted twice."""

from __future__ import annotations

from pathlib import Path

from tests.vsl_lab.campaigns.helpers import assert_exact, motion_campaign, wait_campaign
from tests.vsl_lab.conftest import ServerProcess


def _items(client, campaign_id: int) -> list[dict]:  # type: ignore[no-untyped-def]
    items = client.get("/api/v1/queue/history", params={"limit": 500}).json()["items"]
    return [it for it in items if it.get("campaign_id") == campaign_id]


def test_campaign_survives_a_killed_server(tmp_path: Path) -> None:
    db = tmp_path / "lab.sqlite3"
    body = motion_campaign(6, 0.9, parallel=2)
    body["base"] = {**body["base"], "realtime": True}  # a run lasts a second or two
    first = ServerProcess(db, tmp_path / "first.log")
    first.start()
    try:
        with first.client() as c:
            campaign_id = c.post("/api/v1/campaigns", json=body).json()["id"]

            def killable(view: dict) -> bool:
                running = [t for t in view["trials"] if t["state"] == "running"]
                return view["counts"]["complete"] >= 1 and any(
                    c.get(f"/api/v1/queue/items/{t['item_ids'][0]}").json()["state"]
                    == "running" for t in running)

            before = wait_campaign(c, campaign_id, killable)
        first.kill()
    finally:
        first.stop()
    second = ServerProcess(db, tmp_path / "second.log")
    second.start()
    try:
        with second.client() as c:
            view = wait_campaign(c, campaign_id)
            items = _items(c, campaign_id)
    finally:
        second.stop()
    assert view["state"] == "completed"
    assert_exact(view, items)
    trials = {t["number"]: t for t in view["trials"]}
    for t in before["trials"]:  # what was told before the kill stays as it was
        if t["state"] == "complete":
            assert trials[t["number"]]["values"] == t["values"]
    killed = [t for t in view["trials"] if t["state"] == "failed"]
    assert killed, "a run was in flight at the kill"
    for t in killed:
        assert "interrupted" in t["error"]
        (retry,) = [r for r in view["trials"] if r["retry_of"] == t["number"]]
        assert retry["params"] == t["params"] and retry["state"] == "complete"
    assert view["counts"]["complete"] == 6


def test_campaign_survives_a_killed_worker(tmp_path: Path) -> None:
    """An API process (the driver) and a worker process; the worker is killed mid-trial and a
    new one started: the API recovers the dead worker's item once its lease expires, the
    driver fails that trial once and retries it, and the campaign ends exact."""
    db = tmp_path / "lab.sqlite3"
    body = motion_campaign(5, 0.9, parallel=1)
    body["base"] = {**body["base"], "realtime": True}
    api = ServerProcess(db, tmp_path / "api.log", "api")
    workers = [ServerProcess(db, tmp_path / f"worker{i}.log", "worker") for i in range(2)]
    for w in workers:
        w.env["VSL_LAB_WORKER_LEASE_S"] = "3"
    api.start()
    workers[0].start()
    try:
        with api.client() as c:
            campaign_id = c.post("/api/v1/campaigns", json=body).json()["id"]

            def running(view: dict) -> bool:
                return any(c.get(f"/api/v1/queue/items/{t['item_ids'][0]}").json()["state"]
                           == "running" for t in view["trials"] if t["state"] == "running")

            wait_campaign(c, campaign_id, running)
            workers[0].kill()
            workers[1].start()
            view = wait_campaign(c, campaign_id)
            items = _items(c, campaign_id)
    finally:
        for p in (*workers, api):
            p.stop()
    assert view["state"] == "completed"
    assert_exact(view, items)
    (killed,) = [t for t in view["trials"] if t["state"] == "failed"]
    assert "interrupted" in killed["error"]
    (retry,) = [t for t in view["trials"] if t["retry_of"] == killed["number"]]
    assert retry["params"] == killed["params"] and retry["state"] == "complete"
    assert view["counts"]["complete"] == 5
