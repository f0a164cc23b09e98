"""Queue endpoints through the in-process app: submit, batch, interlock, ordering, states."""


import pytest

from tests.vsl_lab.conftest import auth, make_token, wait_item
from vsl.safety import SafetyModel
from vsl.stiffness import link_stiffness_from_pressure

API = "/api/v1"
pytestmark = pytest.mark.both_databases


def test_submit_runs_to_completion_and_stores_the_run(client):
    r = client.post(f"{API}/queue/items", json={"kind": "motion", "controller": "PDESO"})
    assert r.status_code == 201, r.text
    item = wait_item(client, r.json()["id"])
    assert item["state"] == "completed" and item["progress"] == 1.0
    run = client.get(f"{API}/runs/{item['run_id']}").json()
    assert run["status"] == "completed" and run["kind"] == "motion"
    assert run["n_samples"] > 10_000 and run["sample_rate_hz"] == 2000.0
    assert run["controller"] == "PDESO" and run["tracking_error_max_rad"] < 0.005


def test_the_interlock_refuses_a_motion_above_the_hic_limit_with_both_numbers(client):
    # eq. (62) at the link's stiffness at speed: K_min, but no softer than eq. (18) reaches
    limit = SafetyModel().velocity_limit_rad_s(0.01, float(link_stiffness_from_pressure(0.0)))
    r = client.post(f"{API}/queue/items", json={"kind": "motion", "v_max_rad_s": 2.0})
    assert r.status_code == 422
    body = r.json()
    assert body["errors"][0]["path"] == "v_max_rad_s"
    assert "2 rad/s" in body["message"] and f"{limit:.4f}" in body["message"]
    assert client.get(f"{API}/queue/items").json()["count"] == 0


def test_a_batch_is_accepted_whole_or_not_at_all(client):
    client.post(f"{API}/queue/pause")
    bad = {"items": [{"kind": "motion"}, {"kind": "impact", "impact_speed_m_s": -1}]}
    r = client.post(f"{API}/queue/batch", json=bad)
    assert r.status_code == 422
    assert r.json()["errors"][0]["path"] == "items.1.impact_speed_m_s"
    assert client.get(f"{API}/queue/items").json()["count"] == 0
    good = {"items": [{"kind": "motion"}, {"kind": "impact"}, {"kind": "motion", "seed": 2}]}
    r = client.post(f"{API}/queue/batch", json=good)
    assert r.status_code == 201
    items = r.json()["items"]
    assert [it["position"] for it in items] == [1, 2, 3]
    assert len({it["batch_id"] for it in items}) == 1


def test_move_cancel_clear_and_history(client):
    client.post(f"{API}/queue/pause")
    ids = [client.post(f"{API}/queue/items", json={"kind": "motion", "seed": s}).json()["id"]
           for s in range(4)]
    r = client.post(f"{API}/queue/items/{ids[3]}/move", json={"position": 1})
    assert r.status_code == 200
    order = [it["id"] for it in client.get(f"{API}/queue/items").json()["items"]]
    assert order == [ids[3], ids[0], ids[1], ids[2]]
    assert client.post(f"{API}/queue/items/{ids[0]}/cancel").json()["state"] == "cancelled"
    queued = client.get(f"{API}/queue/items").json()["items"]
    assert [(it["id"], it["position"]) for it in queued] == [(ids[3], 1), (ids[1], 2),
                                                              (ids[2], 3)]
    assert client.post(f"{API}/queue/items/{ids[0]}/cancel").status_code == 409
    assert client.post(f"{API}/queue/clear").status_code == 200
    assert client.get(f"{API}/queue/items").json()["count"] == 0
    history = client.get(f"{API}/queue/history").json()["items"]
    assert {it["state"] for it in history} == {"cancelled"} and len(history) == 4


def test_pause_holds_the_queue_and_resume_releases_it(client):
    client.post(f"{API}/queue/pause")
    item_id = client.post(f"{API}/queue/items", json={"kind": "impact"}).json()["id"]
    import time

    time.sleep(0.6)
    assert client.get(f"{API}/queue/items/{item_id}").json()["state"] == "queued"
    assert client.get(f"{API}/queue").json()["paused"] is True
    client.post(f"{API}/queue/resume")
    assert wait_item(client, item_id)["state"] == "completed"


def test_abort_stops_the_running_item_and_keeps_the_run(client):
    item_id = client.post(f"{API}/queue/items", json={"kind": "motion", "realtime": True}
                          ).json()["id"]
    wait_item(client, item_id, states=("running",))
    import time

    time.sleep(0.8)
    assert client.post(f"{API}/queue/abort").status_code == 200
    item = wait_item(client, item_id)
    assert item["state"] == "aborted"
    run = client.get(f"{API}/runs/{item['run_id']}").json()
    assert run["status"] == "aborted" and run["n_samples"] > 0
    assert "aborted by admin" in run["error"]
    series = client.get(f"{API}/runs/{run['id']}/series",
                        params={"channels": "q1_dot_ref_rad_s"}).json()
    v = series["channels"]["q1_dot_ref_rad_s"]
    assert abs(v[-1]) < 1e-9  # the jerk-limited stop came to rest
    assert max(abs(x) for x in v) <= 1.0 + 1e-9
    assert client.post(f"{API}/queue/abort").status_code == 409  # nothing is running


def test_estop_blocks_the_queue_until_reset_and_resume(client):
    client.post(f"{API}/rig/estop")
    assert client.get(f"{API}/rig").json()["estopped"] is True
    item_id = client.post(f"{API}/queue/items", json={"kind": "impact"}).json()["id"]
    import time

    time.sleep(0.6)
    assert client.get(f"{API}/queue/items/{item_id}").json()["state"] == "queued"
    client.post(f"{API}/rig/reset")
    time.sleep(0.6)  # a reset alone does not restart the queue (issue 10, finding 4)
    assert client.get(f"{API}/queue/items/{item_id}").json()["state"] == "queued"
    client.post(f"{API}/queue/resume")
    assert wait_item(client, item_id)["state"] == "completed"


@pytest.mark.parametrize(
    ("payload", "path"),
    [
        ({"kind": "motion", "v_max_rad_s": -1}, "v_max_rad_s"),
        ({"kind": "motion", "a_max_rad_s2": "fast"}, "a_max_rad_s2"),
        ({"kind": "motion", "controller": "PID"}, "controller"),
        ({"kind": "motion", "k_min_n_per_m": 50.0}, "k_min_n_per_m"),
        ({"kind": "motion", "gains": {"kp": 0}}, "gains.kp"),
        ({"kind": "motion", "colour": "red"}, "colour"),
        ({"kind": "teleport"}, "body"),
        ({"kind": "impact", "covering": "rubber"}, "covering"),
        ({"kind": "impact", "impact_speed_m_s": 3.0}, "impact_speed_m_s"),
    ],
)
def test_bad_specs_get_a_422_naming_the_field(client, payload, path):
    r = client.post(f"{API}/queue/items", json=payload)
    assert r.status_code == 422, r.text
    paths = [e["path"] for e in r.json()["errors"]]
    assert path in paths or any(p.startswith(path) for p in paths), paths
    assert r.json()["message"]


def test_nan_is_refused(client):
    r = client.post(f"{API}/queue/items", content='{"kind": "motion", "v_max_rad_s": NaN}',
                    headers={"content-type": "application/json"})
    assert r.status_code == 422
    assert r.json()["message"]
    assert client.get(f"{API}/queue/items").json()["count"] == 0


def test_unknown_ids_are_404(client):
    assert client.get(f"{API}/queue/items/999").status_code == 404
    assert client.post(f"{API}/queue/items/999/cancel").status_code == 404
    assert client.get(f"{API}/runs/999").status_code == 404
    body = client.get(f"{API}/runs/999").json()
    assert body["message"] == "no run with id 999"


def test_roles(client):
    viewer = make_token(client, "viewer")
    operator = make_token(client, "operator")
    spec = {"kind": "impact"}
    assert client.post(f"{API}/queue/items", json=spec, headers={"Authorization": ""}
                       ).status_code == 401
    assert client.post(f"{API}/queue/items", json=spec,
                       headers={"Authorization": "Bearer nope-nope-nope-nope"}).status_code == 401
    r = client.post(f"{API}/queue/items", json=spec, headers=auth(viewer))
    assert r.status_code == 403 and "operator" in r.json()["message"]
    assert client.get(f"{API}/queue/items", headers=auth(viewer)).status_code == 200
    assert client.post(f"{API}/queue/items", json=spec, headers=auth(operator)).status_code == 201
    assert client.get(f"{API}/tokens", headers=auth(operator)).status_code == 403
    tokens = client.get(f"{API}/tokens").json()["items"]
    assert all("token" not in t and "token_hash" not in t for t in tokens)
    # a revoked token stops working
    vid = next(t["id"] for t in tokens if t["name"] == "viewer-user")
    client.delete(f"{API}/tokens/{vid}")
    assert client.get(f"{API}/queue/items", headers=auth(viewer)).status_code == 401


def test_tokens_are_stored_hashed(client, settings):
    import hashlib

    secret = make_token(client, "operator")
    if settings.sqlite_path is not None:  # the database's bytes on disk
        files = [settings.sqlite_path, settings.sqlite_path.with_name("lab.sqlite3-wal")]
        raw = b"".join(f.read_bytes() for f in files if f.exists())
    else:  # PostgreSQL: every table as pg_dump writes it
        import subprocess

        from vsl_lab.db.engine import libpq_url, pg_tool

        raw = subprocess.run([pg_tool("pg_dump"), "--data-only", libpq_url(
            settings.database_url)], capture_output=True, check=True).stdout
    assert hashlib.sha256(secret.encode()).hexdigest().encode() in raw  # the hash is there
    assert secret.encode() not in raw  # the secret is not


def test_the_audit_log_records_who_did_what(client):
    operator = make_token(client, "operator")
    item = client.post(f"{API}/queue/items", json={"kind": "impact"}, headers=auth(operator))
    client.post(f"{API}/queue/pause", headers=auth(operator))
    client.post(f"{API}/rig/estop", headers=auth(operator))
    client.post(f"{API}/rig/reset")
    log = client.get(f"{API}/audit").json()["items"]
    actions = [(e["actor"], e["action"]) for e in log]
    assert ("operator-user", "submit") in actions and ("operator-user", "pause") in actions
    assert ("operator-user", "estop") in actions and ("admin", "reset") in actions
    assert ("admin", "token_create") in actions
    submit = next(e for e in log if e["action"] == "submit")
    assert submit["target"] == str(item.json()["id"])
    only = client.get(f"{API}/audit", params={"action": "estop"}).json()["items"]
    assert [e["action"] for e in only] == ["estop"]
    assert client.get(f"{API}/audit", headers=auth(operator)).status_code == 403


@pytest.mark.both_databases
def test_the_item_list_carries_the_queue_state_of_the_same_snapshot(client, database_url):
    """One answer for a page that shows both (issue 21 item 5): each live item once, running
    first, the queued in order, with the state that ``GET /queue`` gives."""
    from sqlalchemy.orm import Session

    from vsl_lab.db.engine import make_engine
    from vsl_lab.db.models import QueueItem

    client.post(f"{API}/queue/pause")
    ids = [client.post(f"{API}/queue/items", json={"kind": "impact", "seed": s}).json()["id"]
           for s in range(4)]
    engine = make_engine(database_url)
    with Session(engine) as s, s.begin():  # as a worker's claim leaves it: running, no position
        it = s.get(QueueItem, ids[0])  # claims take the head
        assert it is not None
        it.state, it.position, it.worker_id = "running", None, "w-test"
    engine.dispose()
    body = client.get(f"{API}/queue/items").json()
    assert [it["id"] for it in body["items"]] == [ids[0], ids[1], ids[2], ids[3]]
    assert [it["position"] for it in body["items"]] == [None, 1, 2, 3]
    assert body["queued"] == 3 and body["running_item_ids"] == [ids[0]]
    q = client.get(f"{API}/queue").json()
    assert (q["paused"], q["queued"], q["running_item_id"]) == (True, 3, ids[0])
    assert body["paused"] is True


def test_the_item_list_numbers_its_queued_items_from_1_when_a_claim_lands_mid_answer(
        client, database_url, monkeypatch):
    """Found by the browser test of the live queue (issue 21 item 5): the list read the
    queue's head and its items in two statements, and a worker claiming the head between them
    made the page number the queued items 2…n+1. Here the claim lands just before the items
    are read: the answer still numbers them 1…n."""
    from sqlalchemy.orm import Session

    from vsl_lab.db.engine import make_engine
    from vsl_lab.services import queue

    client.post(f"{API}/queue/pause")
    ids = [client.post(f"{API}/queue/items", json={"kind": "impact", "seed": s}).json()["id"]
           for s in range(4)]
    engine = make_engine(database_url)
    read_items = queue.active

    def claimed_first(session):
        with Session(engine) as other, other.begin():  # a worker elsewhere takes the head
            assert [it.id for it in queue.claim_next(other, "w-test")] == [ids[0]]
        return read_items(session)

    monkeypatch.setattr(queue, "active", claimed_first)
    try:
        body = client.get(f"{API}/queue/items").json()
    finally:
        engine.dispose()
    assert [(it["id"], it["position"]) for it in body["items"]] == [
        (ids[0], None), (ids[1], 1), (ids[2], 2), (ids[3], 3)]
