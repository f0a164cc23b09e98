"""Red team, issue 14: the calibration loop on PostgreSQL as well as SQLite (none of the lead's
calibration tests is marked ``both_databases``).

Oracle: the plant the runs were made on (an excitation asked with Coulomb friction 0.035 N·m;
the fit starts from 0.02), and the run record of a motion claimed while it is active.
"""

from __future__ import annotations

import pytest

from tests.vsl_lab.conftest import wait_item

API = "/api/v1"
pytestmark = pytest.mark.both_databases
EXCITE = {"kind": "excitation", "multisine_s": 1.0, "rest_s": 0.2, "settle_s": 0.2,
          "moves_rad": [0.5], "v_max_rad_s": 0.7, "stiffness_levels_n_per_m": [600.0],
          "imperfections": {"coulomb_friction_nm": 0.035, "strain_gauge_noise_m": 0.0}}


def test_calibrate_activate_and_record_on_both_databases(client, database_url):
    r = client.post(f"{API}/queue/items", json=EXCITE)
    assert r.status_code == 201, r.text
    run = wait_item(client, r.json()["id"], timeout_s=120)
    assert run["state"] == "completed", run
    r = client.post(f"{API}/calibrations", json={"run_ids": [run["run_id"], run["run_id"]],
                                                 "fit": ["coulomb_friction_nm"]})
    assert r.status_code == 201, r.text
    cal = r.json()
    assert cal["run_ids"] == [run["run_id"]]  # duplicates collapse
    item = wait_item(client, cal["item_id"], timeout_s=180)
    assert item["state"] == "completed", item
    cal = client.get(f"{API}/calibrations/{cal['id']}").json()
    assert cal["status"] == "completed", cal
    est = cal["result"]["estimates"]["coulomb_friction_nm"]
    assert abs(est - 0.035) < 0.01 * 0.035, est
    assert client.post(f"{API}/calibrations/{cal['id']}/activate").status_code == 200
    assert client.get(f"{API}/calibrations").json()["active_id"] == cal["id"]
    r = client.post(f"{API}/queue/items", json={"kind": "motion", "controller": "PD",
                                                "target_angle_rad": 0.3, "settle_s": 0.1})
    assert r.status_code == 201, r.text
    done = wait_item(client, r.json()["id"], timeout_s=120)
    assert client.get(f"{API}/runs/{done['run_id']}").json()["calibration_id"] == cal["id"]
    view = client.get(f"{API}/calibrations/{cal['id']}/fit",
                      params={"run_id": run["run_id"], "max_points": 10})
    assert view.status_code == 200, view.text
    assert len(view.json()["t_s"]) <= 10
    assert client.post(f"{API}/calibrations/deactivate").status_code == 200
    assert client.get(f"{API}/calibrations").json()["active_id"] is None
