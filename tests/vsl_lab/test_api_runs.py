"""Runs through the API: stored results equal the core's, series formats, compare, annotate."""

import io
import json

import numpy as np
import pytest

from tests.vsl_lab.conftest import wait_item
from vsl.impact import ImpactExperiment, simulate_impact
from vsl.sim import MotionExperiment, simulate_motion

API = "/api/v1"
pytestmark = pytest.mark.both_databases


@pytest.fixture
def motion_run(client):
    item = client.post(f"{API}/queue/items", json={"kind": "motion", "controller": "PDESO",
                                                   "seed": 3}).json()
    return client.get(f"{API}/runs/{wait_item(client, item['id'])['run_id']}").json()


def test_a_stored_motion_run_equals_the_core_simulation(client, motion_run):
    ref = simulate_motion(MotionExperiment(controller="PDESO", seed=3))
    assert motion_run["tracking_error_max_rad"] == pytest.approx(
        ref.metrics.tracking_error_max_rad, rel=1e-12)
    assert motion_run["tip_deflection_rms_mm"] == pytest.approx(
        ref.metrics.tip_deflection_rms_mm, rel=1e-12)
    s = client.get(f"{API}/runs/{motion_run['id']}/series", params={
        "format": "npz", "channels": "q1_rad,tip_deflection_m"})
    with np.load(io.BytesIO(s.content)) as npz:
        np.testing.assert_array_equal(npz["q1_rad"], ref.q1_rad)
        np.testing.assert_array_equal(npz["tip_deflection_m"], ref.tip_deflection_m)
        np.testing.assert_allclose(npz["t_s"], ref.t, atol=1e-12)


def test_series_range_decimation_and_formats(client, motion_run):
    rid = motion_run["id"]
    full = client.get(f"{API}/runs/{rid}/series", params={"channels": "q1_rad"}).json()
    part = client.get(f"{API}/runs/{rid}/series", params={
        "channels": "q1_rad", "t_start": 1.0, "t_end": 2.0, "decimate": 10}).json()
    t = np.array(full["t_s"])
    keep = np.flatnonzero((t >= 1.0 - 1e-9) & (t <= 2.0 + 1e-9))[::10]
    np.testing.assert_allclose(part["t_s"], t[keep])
    np.testing.assert_array_equal(part["channels"]["q1_rad"],
                                  np.array(full["channels"]["q1_rad"])[keep])
    csv = client.get(f"{API}/runs/{rid}/series", params={"format": "csv", "decimate": 100})
    assert csv.headers["content-type"].startswith("text/csv")
    lines = csv.text.strip().splitlines()
    assert lines[0].split(",")[0] == "t_s" and len(lines[0].split(",")) == 11
    assert len(lines) - 1 == -(-motion_run["n_samples"] // 100)
    bad = client.get(f"{API}/runs/{rid}/series", params={"channels": "nope"})
    assert bad.status_code == 422 and bad.json()["errors"][0]["path"] == "channels"
    assert client.get(f"{API}/runs/{rid}/series", params={"format": "xml"}).status_code == 422


def test_impact_run_metrics_and_filter_queries(client):
    items = client.post(f"{API}/queue/batch", json={"items": [
        {"kind": "impact", "link_mode": m, "covering": c, "impact_speed_m_s": 0.31}
        for m in ("VSL", "CSL") for c in ("rigid", "foam")]}).json()["items"]
    for it in items:
        wait_item(client, it["id"])
    ref = simulate_impact(ImpactExperiment(link_mode="VSL", covering="foam"))
    page = client.get(f"{API}/runs", params={
        "filter": "kind = 'impact' and covering = 'foam' and link_mode = 'VSL'"}).json()
    assert page["count"] == 1
    assert page["items"][0]["hic15"] == pytest.approx(ref.metrics.hic15, rel=1e-12)
    assert page["items"][0]["metrics_extra"]["phases_s"]
    foam = client.get(f"{API}/runs", params={"filter": "covering = 'foam'",
                                             "sort": "-hic15"}).json()["items"]
    assert [r["link_mode"] for r in foam] == ["CSL", "VSL"]  # CSL is the more severe
    bad = client.get(f"{API}/runs", params={"filter": "hic15 <"})
    assert bad.status_code == 422 and bad.json()["errors"][0]["path"] == "filter"
    ids = ",".join(str(r["id"]) for r in foam)
    cmp = client.get(f"{API}/runs/compare", params={"ids": ids}).json()
    assert [r["id"] for r in cmp] == [r["id"] for r in foam]
    assert client.get(f"{API}/runs/compare", params={"ids": "1,x"}).status_code == 422
    assert client.get(f"{API}/runs/compare", params={"ids": "999"}).status_code == 404


def test_tags_and_notes_are_the_only_mutable_parts(client, motion_run):
    rid = motion_run["id"]
    r = client.patch(f"{API}/runs/{rid}", json={"tags": ["fig14", "pdeso"], "note": "baseline"})
    assert r.status_code == 200 and r.json()["tags"] == ["fig14", "pdeso"]
    assert client.get(f"{API}/runs", params={"filter": "tag = 'fig14'"}).json()["count"] == 1
    assert client.patch(f"{API}/runs/{rid}", json={"hic15": 0}).status_code == 422
    assert client.patch(f"{API}/runs/{rid}", json={"tags": ["no spaces"]}).status_code == 422


def test_events_stream_reports_states_and_progress_and_resumes(client):
    start = client.get(f"{API}/queue").json()  # noqa: F841 - touch the app
    item_id = client.post(f"{API}/queue/items", json={"kind": "impact"}).json()["id"]
    wait_item(client, item_id)
    events = []
    with client.stream("GET", f"{API}/events", params={"since": 0, "max_seconds": 1}) as r:
        assert r.headers["content-type"].startswith("text/event-stream")
        block: dict = {}
        for line in r.iter_lines():
            if line.startswith("id: "):
                block["id"] = int(line[4:])
            elif line.startswith("event: "):
                block["event"] = line[7:]
            elif line.startswith("data: "):
                block["data"] = json.loads(line[6:])
            elif line == "" and block:
                events.append(block)
                block = {}
    mine = [e for e in events if e["data"].get("item_id") == item_id]
    states = [e["data"]["state"] for e in mine if e["event"] == "item"]
    assert states == ["queued", "running", "completed"]
    assert any(e["event"] == "progress" for e in mine)
    assert [e["id"] for e in events] == sorted(e["id"] for e in events)
    # resume after the second event: the rest arrives, nothing twice
    resumed = []
    with client.stream("GET", f"{API}/events", params={"max_seconds": 0.5},
                       headers={"Last-Event-ID": str(events[1]["id"])}) as r:
        resumed = [int(line[4:]) for line in r.iter_lines() if line.startswith("id: ")]
    assert resumed == [e["id"] for e in events[2:]]
