"""Contact calibrations through the API (issue 23 item 4): a covering's contact law fitted to
stored impact runs in a worker, checked on a held-out impact, activated beside the plant's
calibration, and then used by the interlock's impact prediction — which it can tighten only.

The oracle is the law the runs were made on: the impacts are submitted with their own
``contact`` (100× the default rigid stiffness, exponent 1.6, restitution 0.55), which the
simulated rig strikes with; the calibration starts from the default law and must give it back.
"""

from __future__ import annotations

import pytest

from tests.vsl_lab.conftest import wait_item

API = "/api/v1"
TRUTH = {"stiffness": 1e9, "exponent": 1.6, "restitution": 0.55}


def _impacts(client, speeds: list[float]) -> list[int]:
    r = client.post(f"{API}/queue/batch", json={"items": [
        {"kind": "impact", "link_mode": "CSL", "covering": "rigid", "impact_speed_m_s": v,
         "contact": TRUTH, "seed": i, "record_s": 0.05} for i, v in enumerate(speeds)]})
    assert r.status_code == 201, r.text
    out = []
    for item in r.json()["items"]:
        done = wait_item(client, item["id"], timeout_s=120)
        assert done["state"] == "completed", done
        out.append(done["run_id"])
    return out


@pytest.fixture
def contact_calibration(client):
    runs = _impacts(client, [0.2, 0.3, 0.25])
    r = client.post(f"{API}/calibrations", json={"kind": "contact", "covering": "rigid",
                                                 "run_ids": runs})
    assert r.status_code == 201, r.text
    cal = r.json()
    assert cal["kind"] == "contact" and cal["covering"] == "rigid" and cal["method"] is None
    assert cal["fit"] == ["stiffness", "exponent", "restitution"]
    assert cal["holdout_run_ids"] == [runs[-1]]  # the last run, by default
    item = wait_item(client, cal["item_id"], timeout_s=180)
    assert item["state"] == "completed", item
    return client, runs, client.get(f"{API}/calibrations/{cal['id']}").json()


def test_the_law_the_impacts_were_made_with_is_recovered_and_reproduces_the_held_out_one(
        contact_calibration):
    _, runs, cal = contact_calibration
    assert cal["status"] == "completed", cal["error"]
    res = cal["result"]
    assert res["kind"] == "contact" and res["covering"] == "rigid"
    est = res["estimates"]
    assert est["stiffness"] == pytest.approx(TRUTH["stiffness"], rel=0.03)
    assert est["exponent"] == pytest.approx(TRUTH["exponent"], abs=0.01)
    assert est["restitution"] == pytest.approx(TRUTH["restitution"], abs=0.01)
    assert res["lack_of_fit"] is False
    assert res["holdout"]["run_ids"] == [runs[-1]] and res["holdout"]["reproduced"] is True
    assert cal["activation_problems"] == []
    law = cal["model"]["contacts"]["rigid"]
    assert law["stiffness"] == pytest.approx(est["stiffness"])


@pytest.mark.safety
def test_an_active_contact_law_tightens_the_interlock_beside_the_plants_calibration(
        contact_calibration):
    client, _, cal = contact_calibration
    spec = {"kind": "impact", "link_mode": "CSL", "covering": "rigid", "impact_speed_m_s": 0.6,
            "record_s": 0.05}
    # the default law predicts ≈ 140 N: accepted on the nominal model
    assert client.post(f"{API}/queue/items", json={**spec, "seed": 7}).status_code == 201
    r = client.post(f"{API}/calibrations/{cal['id']}/activate")
    assert r.status_code == 200, r.text
    # the identified law predicts ≈ 590 N, above the rig's 500 N bound
    refused = client.post(f"{API}/queue/items", json={**spec, "seed": 8})
    assert refused.status_code == 422, refused.text
    error = refused.json()["errors"][0]
    assert error["path"] == "impact_speed_m_s"
    assert "identified contact law(s): rigid" in error["message"]
    # a foam impact (no identified law) is predicted as before
    assert client.post(f"{API}/queue/items", json={**spec, "covering": "foam",
                                                   "force_threshold_n": 2.0,
                                                   "seed": 9}).status_code == 201
    listed = client.get(f"{API}/calibrations").json()
    assert [c["active"] for c in listed["items"] if c["id"] == cal["id"]] == [True]
    assert listed["active_id"] is None  # no motion calibration: the plant stays nominal


@pytest.mark.parametrize(("body", "path"), [
    ({"kind": "contact"}, "covering"),
    ({"kind": "contact", "covering": "rigid", "method": "output_error"}, "method"),
    ({"kind": "contact", "covering": "rigid", "fit": ["damping"]}, "fit"),
    ({"covering": "rigid"}, "covering"),
    ({"method": "newton"}, "method"),
    ({"kind": "contact", "covering": "foam"}, "filter"),  # no foam impacts stored
])
def test_bad_contact_calibrations_are_refused_and_queue_nothing(client, body, path):
    r = client.post(f"{API}/calibrations", json=body)
    assert r.status_code == 422, r.text
    assert r.json()["errors"][0]["path"] == path, r.json()
    assert client.get(f"{API}/queue/items").json()["count"] == 0


def test_motion_runs_are_refused_by_a_contact_calibration(client):
    item = client.post(f"{API}/queue/items", json={"kind": "motion", "controller": "PD",
                                                   "settle_s": 0.1}).json()
    run_id = wait_item(client, item["id"])["run_id"]
    r = client.post(f"{API}/calibrations", json={"kind": "contact", "covering": "rigid",
                                                 "run_ids": [run_id]})
    assert r.status_code == 422 and "impact runs" in r.json()["message"], r.text
