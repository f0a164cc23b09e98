"""Deleting runs (admins only): by id, by ids or by a filter; all or nothing — a recording run or
a calibration's evidence refuses the whole request; queue items keep their history; the series
files go too."""

import pytest

from tests.vsl_lab.conftest import auth, make_token, wait_item
from vsl_lab.db.models import Calibration, QueueItem, Run

API = "/api/v1"
pytestmark = pytest.mark.both_databases


@pytest.fixture
def runs(client):
    """Four impact runs (CSL/VSL × rigid/foam) and one motion run: (item id, run id) each."""
    specs = [{"kind": "impact", "link_mode": m, "covering": c, "impact_speed_m_s": 0.25,
              "force_threshold_n": 2.0 if c == "foam" else 5.0}
             for m in ("CSL", "VSL") for c in ("rigid", "foam")]
    specs.append({"kind": "motion", "controller": "PD"})
    items = client.post(f"{API}/queue/batch", json={"items": specs}).json()["items"]
    done = [wait_item(client, it["id"]) for it in items]
    assert all(it["state"] == "completed" for it in done), done
    return [(it["id"], it["run_id"]) for it in done]


def _listed(client):
    body = client.get(f"{API}/runs", params={"limit": 1000}).json()
    return {r["id"]: r for r in body["items"]}


def _series_exists(client, run):
    store = client.app.state.lab.series
    return store.fs.exists(store.run_dir(run["kind"], run["id"]))


def test_delete_by_filter_removes_exactly_the_matching_runs_and_their_series(client, runs):
    before = _listed(client)
    expected = {i for i, r in before.items() if r["kind"] == "impact" and r["covering"] == "foam"}
    assert len(expected) == 2 and all(_series_exists(client, before[i]) for i in before)
    r = client.post(f"{API}/runs/delete",
                    json={"filter": "kind = 'impact' and covering = 'foam'"})
    assert r.status_code == 200, r.text
    assert r.json() == {"deleted": 2, "ids": sorted(expected)}
    after = _listed(client)
    assert set(before) - set(after) == expected and set(after) <= set(before)
    assert not any(_series_exists(client, before[i]) for i in expected)
    assert all(_series_exists(client, before[i]) for i in after)
    for item_id, run_id in runs:  # the queue items stay, the deleted runs' unlinked
        item = client.get(f"{API}/queue/items/{item_id}").json()
        assert item["state"] == "completed"
        assert item["run_id"] == (None if run_id in expected else run_id)
    log = client.get(f"{API}/audit", params={"action": "delete_runs"}).json()["items"]
    assert len(log) == 1 and log[0]["actor"] == "admin"
    assert log[0]["detail"]["ids"] == sorted(expected) and log[0]["detail"]["count"] == 2


def test_delete_by_ids_and_one_by_id(client, runs):
    before = _listed(client)
    chosen = [runs[4][1], runs[0][1]]
    r = client.post(f"{API}/runs/delete", json={"ids": chosen})
    assert r.status_code == 200 and r.json() == {"deleted": 2, "ids": sorted(chosen)}
    assert set(before) - set(_listed(client)) == set(chosen)
    assert not any(_series_exists(client, before[i]) for i in chosen)
    one = runs[1][1]
    assert client.delete(f"{API}/runs/{one}").status_code == 204
    assert client.get(f"{API}/runs/{one}").status_code == 404
    assert not _series_exists(client, before[one])
    assert set(before) - set(_listed(client)) == {*chosen, one}
    gone = client.delete(f"{API}/runs/{one}")
    assert gone.status_code == 404 and gone.json()["code"] == "not_found"
    missing = client.post(f"{API}/runs/delete", json={"ids": [runs[2][1], 999999]})
    assert missing.status_code == 404 and "999999" in missing.json()["message"]
    assert runs[2][1] in _listed(client)  # nothing deleted


def test_a_recording_run_refuses_the_whole_request(client, runs):
    lab = client.app.state.lab
    with lab.factory.begin() as session:
        rec = Run(status="running", kind="motion", spec={}, rig_mode="simulated",
                  software_version="test", channels=[], sample_rate_hz=1000.0)
        session.add(rec)
        session.flush()
        rec_id = rec.id
    before = _listed(client)
    r = client.post(f"{API}/runs/delete", json={"ids": [runs[0][1], rec_id]})
    assert r.status_code == 409 and r.json()["code"] == "conflict"
    assert str(rec_id) in r.json()["message"] and str(runs[0][1]) not in r.json()["message"]
    assert _listed(client) == before and _series_exists(client, before[runs[0][1]])
    # a run whose queue item is running, though its row still says otherwise
    with lab.factory.begin() as session:
        session.add(QueueItem(state="running", kind="motion", spec={}, submitted_by="admin",
                              run_id=runs[4][1]))
    r = client.post(f"{API}/runs/delete", json={"filter": "kind = 'motion'"})
    assert r.status_code == 409 and str(runs[4][1]) in r.json()["message"]
    assert _listed(client) == before


def test_a_calibrations_runs_are_refused(client, runs):
    lab = client.app.state.lab
    with lab.factory.begin() as session:
        cal = Calibration(created_by="admin", status="completed", run_ids=[runs[0][1]],
                          holdout_run_ids=[runs[1][1]], fit=["k"])
        session.add(cal)
        session.flush()
        cal_id = cal.id
    before = _listed(client)
    for chosen in ([runs[0][1]], [runs[1][1], runs[2][1]]):
        r = client.post(f"{API}/runs/delete", json={"ids": chosen})
        assert r.status_code == 409, r.text
        assert f"calibration(s) {cal_id}" in r.json()["message"]
    assert client.delete(f"{API}/runs/{runs[1][1]}").status_code == 409
    assert _listed(client) == before
    assert client.post(f"{API}/runs/delete", json={"ids": [runs[2][1]]}).status_code == 200


def test_viewers_and_operators_may_not_delete(client, runs):
    before = _listed(client)
    for role in ("viewer", "operator"):
        token = make_token(client, role)
        r = client.post(f"{API}/runs/delete", json={"ids": [runs[0][1]]}, headers=auth(token))
        assert r.status_code == 403 and r.json()["code"] == "forbidden"
        assert client.delete(f"{API}/runs/{runs[0][1]}", headers=auth(token)).status_code == 403
    assert _listed(client) == before


@pytest.mark.parametrize("body, words", [
    ({}, "either ids"),
    ({"ids": [1], "filter": "kind = 'motion'"}, "not both"),
    ({"filter": "hic15 <"}, ""),
])
def test_bad_requests_get_a_422(client, body, words):
    r = client.post(f"{API}/runs/delete", json=body)
    assert r.status_code == 422 and r.json()["code"] == "invalid", r.text
    assert words in r.json()["message"] + r.json()["errors"][0]["message"]


def test_more_than_the_cap_is_refused(client, runs, monkeypatch):
    from vsl_lab.services import run_delete

    monkeypatch.setattr(run_delete, "DELETE_MAX", 3)
    before = _listed(client)
    r = client.post(f"{API}/runs/delete", json={"filter": "kind = 'impact'"})
    assert r.status_code == 422 and "narrow the filter" in r.json()["message"]
    assert _listed(client) == before


def test_a_campaigns_runs_are_refused(client, runs):
    with client.app.state.lab.factory.begin() as session:
        session.get(Run, runs[3][1]).campaign_id = 7
    before = _listed(client)
    r = client.post(f"{API}/runs/delete", json={"filter": "kind = 'impact'"})
    assert r.status_code == 409 and "campaign(s) 7" in r.json()["message"], r.text
    assert _listed(client) == before
    ok = client.post(f"{API}/runs/delete",
                     json={"filter": "kind = 'impact' and campaign_id = null"})
    assert ok.status_code == 200 and runs[3][1] not in ok.json()["ids"], ok.text
    assert ok.json()["deleted"] == 3


def test_a_series_file_that_cannot_be_removed_is_logged_not_an_error(client, runs, monkeypatch,
                                                                      caplog):
    store = client.app.state.lab.series

    def failing_disk(kind, run_id):
        raise OSError("disk gone")

    monkeypatch.setattr(store, "delete_run", failing_disk)
    r = client.post(f"{API}/runs/delete", json={"ids": [runs[0][1]]})
    assert r.status_code == 200 and r.json()["ids"] == [runs[0][1]], r.text
    assert runs[0][1] not in _listed(client)
    assert f"run {runs[0][1]} deleted, but its series files were not removed" in caplog.text
