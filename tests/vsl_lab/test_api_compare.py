"""Compare takes the runs the user chose (ids, or a filter), never the whole database, and each
run carries the queue item that made it."""

import pytest

from tests.vsl_lab.conftest import wait_item

API = "/api/v1"
pytestmark = pytest.mark.both_databases


@pytest.fixture
def runs(client):
    """Four impact runs (CSL/VSL × rigid/foam) and one motion run, with their queue items."""
    # foam at 0.25 m/s peaks near 5 N: it cuts at 2 N (the interlock refuses a threshold the
    # contact may never reach, issue 19)
    specs = [{"kind": "impact", "link_mode": m, "covering": c, "impact_speed_m_s": 0.25,
              "force_threshold_n": 2.0 if c == "foam" else 5.0}
             for m in ("CSL", "VSL") for c in ("rigid", "foam")]
    specs.append({"kind": "motion", "controller": "PD"})
    items = client.post(f"{API}/queue/batch", json={"items": specs}).json()["items"]
    done = [wait_item(client, it["id"]) for it in items]
    return [(it["id"], it["run_id"]) for it in done]


def test_compare_by_ids_keeps_their_order_and_links_each_run_to_its_item(client, runs):
    chosen = [runs[3], runs[0]]
    got = client.get(f"{API}/runs/compare",
                     params={"ids": ",".join(str(r) for _, r in chosen)}).json()
    assert [r["id"] for r in got] == [r for _, r in chosen]
    assert [r["queue_item_id"] for r in got] == [i for i, _ in chosen]
    one = client.get(f"{API}/runs/{runs[4][1]}").json()
    assert one["queue_item_id"] == runs[4][0]
    assert client.get(f"{API}/queue/items/{runs[4][0]}").json()["run_id"] == runs[4][1]


def test_compare_by_filter_returns_exactly_the_matching_runs(client, runs):
    got = client.get(f"{API}/runs/compare",
                     params={"filter": "kind = 'impact' and covering = 'foam'"}).json()
    listed = client.get(f"{API}/runs", params={
        "filter": "kind = 'impact' and covering = 'foam'", "limit": 1000}).json()["items"]
    assert sorted(r["id"] for r in got) == sorted(r["id"] for r in listed)
    assert len(got) == 2 and {r["link_mode"] for r in got} == {"CSL", "VSL"}
    assert all(r["covering"] == "foam" for r in got)
    by_hic = client.get(f"{API}/runs/compare", params={"filter": "kind = 'impact'",
                                                       "sort": "-hic15"}).json()
    assert [r["hic15"] for r in by_hic] == sorted((r["hic15"] for r in by_hic), reverse=True)


@pytest.mark.parametrize("params, path, words", [
    ({}, "ids", "either ids"),
    ({"ids": "1", "filter": "kind = 'motion'"}, "ids", "not both"),
    ({"ids": "1,x"}, "ids", "comma-separated integers"),
    ({"ids": ""}, "ids", "1 to 500"),
    ({"filter": "hic15 <"}, "filter", ""),
])
def test_bad_compare_requests_get_a_422_naming_the_field(client, runs, params, path, words):
    r = client.get(f"{API}/runs/compare", params=params)
    assert r.status_code == 422, r.text
    body = r.json()
    assert body["errors"][0]["path"] == path
    assert words in body["message"] + body["errors"][0]["message"]


def test_a_filter_matching_too_many_runs_is_refused(client, runs, monkeypatch):
    from vsl_lab.services import runs as service

    monkeypatch.setattr(service, "COMPARE_MAX", 3)
    r = client.get(f"{API}/runs/compare", params={"filter": "kind = 'impact'"})
    assert r.status_code == 422 and "matches 4 runs" in r.json()["message"]
    assert client.get(f"{API}/runs/compare", params={"ids": "999999"}).status_code == 404
