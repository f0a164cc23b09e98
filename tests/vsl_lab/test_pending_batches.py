"""A batch over ``batch_check_inline_max`` items is accepted at once (202), its progress
reaches its total, and then all its items are queued in one transaction, or none and every
refused item is listed with its field; a server killed while checking queues nothing."""

from __future__ import annotations

import time
from collections.abc import Iterator

import pytest
from fastapi.testclient import TestClient

from tests.vsl_lab.conftest import ADMIN, ServerProcess, auth
from vsl_lab.api.app import create_app
from vsl_lab.settings import Settings

API = "/api/v1"


@pytest.fixture
def small_inline(settings: Settings) -> Iterator[TestClient]:
    s = settings.model_copy(update={"batch_check_inline_max": 3, "interlock_workers": 1})
    with TestClient(create_app(s)) as c:
        c.headers.update(auth(ADMIN))
        c.post(f"{API}/queue/pause")  # nothing runs: the queue shows what was queued
        yield c


def _wait_done(client, batch_id: str, timeout_s: float = 300.0) -> dict:
    deadline, seen = time.monotonic() + timeout_s, []
    while time.monotonic() < deadline:
        body = client.get(f"{API}/queue/batches/{batch_id}").json()
        seen.append(body["checked"])
        if body["state"] != "checking":
            assert seen == sorted(seen)  # progress only grows
            return body
        time.sleep(0.05)
    raise AssertionError(f"batch {batch_id} still checking: {body}")


def _motions(n: int) -> list[dict]:
    return [{"kind": "motion", "v_max_rad_s": 0.4 + 0.05 * i, "seed": i, "settle_s": 0.2}
            for i in range(n)]


@pytest.mark.safety
def test_a_large_batch_is_accepted_at_once_then_queued(small_inline):
    small = small_inline.post(f"{API}/queue/batch", json={"items": _motions(3)})
    assert small.status_code == 201 and small.json()["count"] == 3  # inline, as before
    r = small_inline.post(f"{API}/queue/batch", json={"items": _motions(6)})
    assert r.status_code == 202, r.text
    body = r.json()
    assert body["total"] == 6 and body["state"] == "checking" and body["item_ids"] == []
    done = _wait_done(small_inline, body["id"])
    assert done["state"] == "queued" and done["checked"] == 6 and done["refused"] == []
    queued = small_inline.get(f"{API}/queue/items").json()["items"]
    mine = [it for it in queued if it["batch_id"] == body["id"]]
    assert [it["id"] for it in mine] == done["item_ids"] and len(mine) == 6
    assert [it["spec"]["v_max_rad_s"] for it in mine] == [m["v_max_rad_s"] for m in _motions(6)]


@pytest.mark.safety
def test_a_large_batch_with_refused_items_queues_none_and_lists_each(small_inline):
    items = _motions(5)
    items[1] = {**items[1], "v_max_rad_s": 5.0}  # above eq. (62)'s limit
    items[4] = {"kind": "motion", "gains": {"slow_manifold": "paper"}, "controller": "PDESODF",
                "stiffness_mode": "constant", "k_constant_n_per_m": 3900.0}  # unstable
    before = small_inline.get(f"{API}/queue/items").json()["count"]
    r = small_inline.post(f"{API}/queue/batch", json={"items": items})
    assert r.status_code == 202, r.text
    done = _wait_done(small_inline, r.json()["id"])
    assert done["state"] == "refused" and done["checked"] == 5 and done["item_ids"] == []
    assert [(x["index"], x["path"]) for x in done["refused"]] == [
        (1, "items.1.v_max_rad_s"), (4, "items.4.gains")]
    assert "exceeds the HIC-derived limit" in done["refused"][0]["message"]
    assert "unstable" in done["refused"][1]["message"]
    assert small_inline.get(f"{API}/queue/items").json()["count"] == before


def test_an_unknown_batch_is_a_404(small_inline):
    assert small_inline.get(f"{API}/queue/batches/nope").status_code == 404


@pytest.mark.safety
def test_a_server_killed_while_checking_queues_nothing(tmp_path):
    srv = ServerProcess(tmp_path / "lab.sqlite3", tmp_path / "server.log")
    srv.env.update({"VSL_LAB_BATCH_CHECK_INLINE_MAX": "2", "VSL_LAB_INTERLOCK_WORKERS": "1"})
    srv.start()
    try:
        with srv.client() as c:
            c.post(f"{API}/queue/pause")
            items = [{"kind": "motion", "v_max_rad_s": 0.2 + 0.001 * i, "seed": i}
                     for i in range(400)]
            r = c.post(f"{API}/queue/batch", json={"items": items})
            assert r.status_code == 202, r.text
            batch_id = r.json()["id"]
            deadline = time.monotonic() + 300
            while c.get(f"{API}/queue/batches/{batch_id}").json()["checked"] == 0:
                assert time.monotonic() < deadline
                time.sleep(0.05)
        srv.kill()  # halfway: some items checked, none queued
        srv.start()
        with srv.client() as c:
            body = c.get(f"{API}/queue/batches/{batch_id}").json()
            assert body["state"] == "failed", body
            assert 0 < body["checked"] < 400 and body["item_ids"] == []
            assert "nothing was queued" in body["error"]
            assert c.get(f"{API}/queue/items").json()["count"] == 0
    finally:
        srv.stop()


@pytest.mark.safety
def test_a_lab_stopped_while_checking_queues_nothing_and_leaves_no_thread(settings):
    s = settings.model_copy(update={"batch_check_inline_max": 2, "interlock_workers": 1})
    app = create_app(s)
    with TestClient(app) as c:
        c.headers.update(auth(ADMIN))
        c.post(f"{API}/queue/pause")
        items = [{"kind": "motion", "v_max_rad_s": 0.2 + 0.001 * i, "seed": i}
                 for i in range(400)]
        r = c.post(f"{API}/queue/batch", json={"items": items})
        assert r.status_code == 202, r.text
        batch_id = r.json()["id"]
        lab = app.state.lab
        (thread,) = lab.batch_checks.threads
    # the lab stopped with the client: the check ended before the database closed
    assert not thread.is_alive()
    with TestClient(create_app(s)) as c:
        c.headers.update(auth(ADMIN))
        body = c.get(f"{API}/queue/batches/{batch_id}").json()
        assert body["state"] == "failed" and body["item_ids"] == [], body
        assert "stopped while checking" in body["error"]
        assert c.get(f"{API}/queue/items").json()["count"] == 0
