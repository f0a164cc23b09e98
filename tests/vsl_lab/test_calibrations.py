"""Calibrations through the API: queued to the worker, fitted, activated, used, refused.

The oracle is the plant the runs were made on: the simulated rig runs each spec's own
imperfections, so excitation runs asked with Coulomb friction 0.035 N·m (the calibration starts
from the defaults, 0.02) must give back 0.035; once active, the twin and the interlock use it.
"""

from __future__ import annotations

import time

import pytest

from tests.vsl_lab.conftest import auth, make_token, wait_item

API = "/api/v1"
EXCITE = {"kind": "excitation", "multisine_s": 1.5, "rest_s": 0.2, "settle_s": 0.2,
          "moves_rad": [0.6, -0.6], "v_max_rad_s": 0.7,
          "imperfections": {"coulomb_friction_nm": 0.035, "viscous_friction_nms_per_rad": 0.01,
                            # the simulated rig records the plant's true tip deflection: with
                            # no gauge noise it is also what its controller read
                            "strain_gauge_noise_m": 0.0}}


def _excite(client, levels: list[list[float]]) -> list[int]:
    r = client.post(f"{API}/queue/batch", json={"items": [
        {**EXCITE, "stiffness_levels_n_per_m": k, "seed": i} for i, k in enumerate(levels)]})
    assert r.status_code == 201, r.text
    runs = []
    for item in r.json()["items"]:
        done = wait_item(client, item["id"], timeout_s=120)
        assert done["state"] == "completed", done
        runs.append(done["run_id"])
    return runs


def _calibrate(client, **body) -> dict:
    r = client.post(f"{API}/calibrations", json=body)
    assert r.status_code == 201, r.text
    cal = r.json()
    assert cal["status"] == "queued" and cal["item_id"]
    item = wait_item(client, cal["item_id"], timeout_s=180)
    assert item["state"] == "completed", item
    return client.get(f"{API}/calibrations/{cal['id']}").json()


@pytest.fixture
def calibrated(client):
    runs = _excite(client, [[600.0], [3900.0]])
    cal = _calibrate(client, filter="kind = 'excitation'",
                     fit=["coulomb_friction_nm", "viscous_friction_nms_per_rad"], note="test")
    return client, runs, cal


def test_a_calibration_recovers_the_plant_its_runs_were_made_on(calibrated):
    client, runs, cal = calibrated
    assert cal["status"] == "completed" and sorted(cal["run_ids"]) == sorted(runs)
    est, err = cal["result"]["estimates"], cal["result"]["stderr"]
    assert abs(est["coulomb_friction_nm"] - 0.035) < 0.01 * 0.035
    assert abs(est["viscous_friction_nms_per_rad"] - 0.01) < 0.03 * 0.01
    assert 0 < err["coulomb_friction_nm"] < 0.01 * 0.035
    rms = cal["result"]["residual_rms"]
    assert rms["torque_nm"] < cal["result"]["initial_residual_rms"]["torque_nm"]
    assert cal["model"]["imperfections"]["coulomb_friction_nm"] == pytest.approx(
        est["coulomb_friction_nm"])
    assert cal["created_by"] and cal["active"] is False and cal["note"] == "test"
    listed = client.get(f"{API}/calibrations").json()
    assert listed["count"] == 1 and listed["active_id"] is None

    view = client.get(f"{API}/calibrations/{cal['id']}/fit",
                      params={"run_id": runs[0], "max_points": 500}).json()
    torque = view["channels"]["torque_nm"]
    assert len(view["t_s"]) == len(torque["measured"]) <= 500
    assert torque["rms_calibrated"] < 0.5 * torque["rms_nominal"]
    assert set(view["channels"]) == {"q1_rad", "q1_dot_rad_s", "torque_nm", "tip_deflection_m"}


def test_the_active_calibration_is_what_the_twin_runs_and_runs_record(calibrated):
    client, _, cal = calibrated
    before = client.post(f"{API}/queue/items", json={"kind": "motion", "controller": "PD"})
    nominal_run = client.get(f"{API}/runs/{wait_item(client, before.json()['id'])['run_id']}")
    r = client.post(f"{API}/calibrations/{cal['id']}/activate")
    assert r.status_code == 200 and r.json()["active"] is True
    assert client.get(f"{API}/calibrations").json()["active_id"] == cal["id"]
    time.sleep(1.1)  # every process sees an activation within the model cache's 1 s
    after = client.post(f"{API}/queue/items", json={"kind": "motion", "controller": "PD"})
    twin_run = client.get(f"{API}/runs/{wait_item(client, after.json()['id'])['run_id']}")
    assert nominal_run.json()["calibration_id"] is None
    assert twin_run.json()["calibration_id"] == cal["id"]
    # the same spec (default friction 0.02) now runs on the calibrated plant (0.035): PD's
    # friction-limited tracking error grows with the friction
    assert twin_run.json()["tracking_error_max_rad"] > \
        1.2 * nominal_run.json()["tracking_error_max_rad"]
    assert client.post(f"{API}/calibrations/deactivate").status_code == 200
    assert client.get(f"{API}/calibrations").json()["active_id"] is None


@pytest.mark.parametrize(("body", "path"), [
    ({"fit": ["no_such_parameter"]}, "fit"), ({"fit": []}, "fit"),
    ({"fit": ["nominal_payload_scale"]}, "fit"), ({"fit": ["strain_gauge_noise_m"]}, "fit"),
    ({"filter": "kind = 'impact'"}, "filter"), ({"filter": "controller = 'XYZ'"}, None),
    ({"run_ids": [999]}, "run_ids"), ({"filter": "id > 0", "unknown": 1}, None),
])
def test_bad_calibrations_are_refused_and_queue_nothing(client, body, path):
    r = client.post(f"{API}/calibrations", json=body)
    assert r.status_code == 422, r.text
    if path is not None:
        assert r.json()["errors"][0]["path"] == path, r.json()
    assert client.get(f"{API}/queue/items").json()["count"] == 0
    assert client.get(f"{API}/calibrations").json()["count"] == 0


def test_impact_runs_cannot_be_calibrated_on_and_unknowns_are_404(client):
    item = client.post(f"{API}/queue/items", json={"kind": "impact"}).json()
    run_id = wait_item(client, item["id"])["run_id"]
    r = client.post(f"{API}/calibrations", json={"run_ids": [run_id]})
    assert r.status_code == 422 and "impact" in r.json()["message"]
    assert client.get(f"{API}/calibrations/77").status_code == 404
    assert client.post(f"{API}/calibrations/77/activate").status_code == 404


def test_only_operators_calibrate_and_a_queued_calibration_cannot_be_activated(client):
    _excite(client, [[1000.0]])
    viewer = make_token(client, "viewer")
    r = client.post(f"{API}/calibrations", json={}, headers=auth(viewer))
    assert r.status_code == 403
    client.post(f"{API}/queue/pause")
    cal = client.post(f"{API}/calibrations", json={}).json()
    assert client.post(f"{API}/calibrations/{cal['id']}/activate").status_code == 409
    assert client.get(f"{API}/calibrations/{cal['id']}/fit",
                      params={"run_id": cal["run_ids"][0]}).status_code == 409
    assert client.get(f"{API}/calibrations/{cal['id']}/fit",
                      params={"run_id": 12345}).status_code == 422


def test_a_running_calibration_can_be_aborted_and_says_so(client):
    runs = _excite(client, [[600.0], [3900.0]])
    client.post(f"{API}/queue/pause")
    cal = client.post(f"{API}/calibrations", json={"run_ids": runs}).json()
    client.post(f"{API}/queue/resume")
    deadline = time.monotonic() + 60
    while client.get(f"{API}/queue/items/{cal['item_id']}").json()["state"] == "queued":
        assert time.monotonic() < deadline
        time.sleep(0.02)
    assert client.post(f"{API}/queue/abort").status_code == 200
    item = wait_item(client, cal["item_id"], timeout_s=60)
    assert item["state"] == "aborted", item
    after = client.get(f"{API}/calibrations/{cal['id']}").json()
    assert after["status"] == "cancelled" and after["model"] is None
    assert client.post(f"{API}/calibrations/{cal['id']}/activate").status_code == 409
