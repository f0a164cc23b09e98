"""The queue's history, resubmit (as it was, or edited), moves both ways, one set of state
words, and the notice that the simulator is compiling — over the API of the in-process app."""

from __future__ import annotations

import pytest

from tests.vsl_lab.conftest import wait_item
from vsl_lab.db.states import QUEUE_STATES
from vsl_lab.services import rig_runs

API = "/api/v1"
pytestmark = pytest.mark.both_databases


def _queued(client) -> list[tuple[int, int]]:
    return [(it["id"], it["position"]) for it in client.get(f"{API}/queue/items").json()["items"]
            if it["state"] == "queued"]


def test_finished_items_are_in_the_history_with_their_runs(client):
    ids = [client.post(f"{API}/queue/items", json={"kind": "impact", "seed": s}).json()["id"]
           for s in range(3)]
    for i in ids:
        assert wait_item(client, i)["state"] == "completed"
    history = client.get(f"{API}/queue/history").json()["items"]
    assert [it["id"] for it in history] == ids[::-1]  # newest first
    for it in history:
        run = client.get(f"{API}/runs/{it['run_id']}").json()
        assert run["status"] == it["state"] == "completed"
        assert run["spec"]["seed"] == it["spec"]["seed"]
    older = client.get(f"{API}/queue/history", params={"before_id": ids[2], "limit": 1}).json()
    assert [it["id"] for it in older["items"]] == [ids[1]]


def test_resubmit_queues_the_same_spec_or_an_edited_one_at_the_end(client):
    done = client.post(f"{API}/queue/items", json={"kind": "impact", "seed": 4}).json()["id"]
    source = wait_item(client, done)
    client.post(f"{API}/queue/pause")
    other = client.post(f"{API}/queue/items", json={"kind": "motion"}).json()["id"]
    r = client.post(f"{API}/queue/items/{done}/resubmit")
    assert r.status_code == 201, r.text
    again = r.json()
    assert again["id"] not in (done, other) and again["state"] == "queued"
    assert again["spec"] == source["spec"] and again["position"] == 2 and again["run_id"] is None
    edited = dict(source["spec"], seed=9, impact_speed_m_s=0.25)
    r = client.post(f"{API}/queue/items/{done}/resubmit", json=edited)
    assert r.status_code == 201, r.text
    assert r.json()["spec"]["seed"] == 9 and r.json()["spec"]["impact_speed_m_s"] == 0.25
    assert _queued(client) == [(other, 1), (again["id"], 2), (r.json()["id"], 3)]
    log = client.get(f"{API}/audit", params={"action": "resubmit"}).json()["items"]
    assert {e["detail"]["source_item_id"] for e in log} == {done}
    # a queued item may be resubmitted as well (a copy; the original stays where it is)
    assert client.post(f"{API}/queue/items/{other}/resubmit").status_code == 201
    assert _queued(client)[0] == (other, 1)


def test_an_edited_resubmit_meets_the_interlock_like_any_submission(client):
    client.post(f"{API}/queue/pause")
    item = client.post(f"{API}/queue/items", json={"kind": "motion"}).json()
    r = client.post(f"{API}/queue/items/{item['id']}/resubmit",
                    json=dict(item["spec"], v_max_rad_s=2.0))
    assert r.status_code == 422
    assert r.json()["errors"][0]["path"] == "v_max_rad_s"
    assert "exceeds the HIC-derived limit" in r.json()["message"]
    r = client.post(f"{API}/queue/items/{item['id']}/resubmit", json={"kind": "nothing"})
    assert r.status_code == 422 and r.json()["errors"]
    assert client.post(f"{API}/queue/items/999999/resubmit").status_code == 404
    assert _queued(client) == [(item["id"], 1)]


def test_moves_go_down_as_well_as_up(client):
    client.post(f"{API}/queue/pause")
    ids = [client.post(f"{API}/queue/items", json={"kind": "impact", "seed": s}).json()["id"]
           for s in range(4)]
    r = client.post(f"{API}/queue/items/{ids[0]}/move", json={"position": 3})
    assert r.status_code == 200 and r.json()["position"] == 3
    assert _queued(client) == [(ids[1], 1), (ids[2], 2), (ids[0], 3), (ids[3], 4)]
    r = client.post(f"{API}/queue/items/{ids[1]}/move", json={"position": 99})
    assert r.json()["position"] == 4  # past the end: last
    assert [i for i, _ in _queued(client)] == [ids[2], ids[0], ids[3], ids[1]]
    r = client.post(f"{API}/queue/items/{ids[1]}/move", json={"position": 0})
    assert r.status_code == 422 and r.json()["errors"][0]["path"].endswith("position")


def test_every_answer_and_event_uses_the_same_state_words(client):
    ids = [client.post(f"{API}/queue/items", json={"kind": "impact"}).json()["id"]]
    wait_item(client, ids[0])
    client.post(f"{API}/queue/pause")
    ids.append(client.post(f"{API}/queue/items", json={"kind": "impact"}).json()["id"])
    client.post(f"{API}/queue/items/{ids[1]}/cancel")
    words = {it["state"] for it in client.get(f"{API}/queue/history").json()["items"]}
    words |= {client.get(f"{API}/queue/items/{i}").json()["state"] for i in ids}
    events = client.app.state.lab.bus.since(0)
    words |= {e.data["state"] for e in events if e.type == "item"}
    assert words == {"queued", "running", "completed", "cancelled"} <= set(QUEUE_STATES)


def test_the_first_item_of_a_kind_says_the_simulator_is_compiling(client, monkeypatch):
    # in this process the kernels are compiled already: the notice is made due at once
    monkeypatch.setattr(rig_runs, "COMPILING_AFTER_S", 0.0)
    first = client.post(f"{API}/queue/items", json={"kind": "impact"}).json()["id"]
    wait_item(client, first)
    second = client.post(f"{API}/queue/items", json={"kind": "impact", "seed": 2}).json()["id"]
    wait_item(client, second)
    progress = [e.data for e in client.app.state.lab.bus.since(0) if e.type == "progress"]
    notices = [p for p in progress if p.get("stage") == "compiling"]
    assert [p["item_id"] for p in notices] == [first]  # once per kind and process
    assert notices[0]["percent"] == 0.0 and "compiling the simulator" in notices[0]["message"]
    assert {p.get("stage") for p in progress if p["item_id"] == second} <= {"running", "ended"}
