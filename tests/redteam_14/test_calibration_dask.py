"""Red team, issue 14: the Dask compute path runs the active calibration's plant and records it.

Oracle: the core's own simulation of the spec on the calibrated plant (controller built on the
nominal rig, as the lab's rigs build it), and on the nominal plant, which must differ.
"""

from __future__ import annotations

from dataclasses import replace

import pytest
from fastapi.testclient import TestClient

from tests.vsl_lab.conftest import ADMIN, auth, wait_item
from vsl import simulate_motion
from vsl.params import RigParams
from vsl.sim import MotionExperiment
from vsl.twin import RigModel
from vsl_lab.api.app import create_app
from vsl_lab.db.models import Calibration

API = "/api/v1"
MODEL = RigModel(replace(RigParams(), payload_mass_kg=0.1), {"coulomb_friction_nm": 0.04})


def test_a_cluster_item_runs_the_calibrated_plant(settings):
    with TestClient(create_app(settings.model_copy(update={"compute": "local-dask",
                                                           "compute_workers": 1}))) as c:
        c.headers.update(auth(ADMIN))
        with c.app.state.lab.factory.begin() as s:
            cal = Calibration(created_by="redteam", status="completed", run_ids=[1],
                              fit=["payload_mass_kg", "coulomb_friction_nm"],
                              result={"estimates": {}}, active=False, model=MODEL.to_dict())
            s.add(cal)
            s.flush()
            cal_id = int(cal.id)
        assert c.post(f"{API}/calibrations/{cal_id}/activate").status_code == 200
        spec = {"kind": "motion", "seed": 3, "v_max_rad_s": 0.8}  # below the calibrated VC
        r = c.post(f"{API}/queue/batch", json={"items": [spec]})
        assert r.status_code == 201, r.text
        item = wait_item(c, r.json()["items"][0]["id"], timeout_s=180)
        assert item["state"] == "completed", item
        assert c.app.state.lab.compute is not None and c.app.state.lab.compute.completed == 1
        run = c.get(f"{API}/runs/{item['run_id']}").json()
    assert run["calibration_id"] == cal_id
    exp = MotionExperiment(seed=3, v_max_rad_s=0.8)
    twin = simulate_motion(MODEL.apply(exp), MODEL.params, controller_params=RigParams())
    nominal = simulate_motion(exp)
    assert run["tip_deflection_rms_mm"] == pytest.approx(twin.metrics.tip_deflection_rms_mm,
                                                         rel=1e-9)
    assert run["tip_deflection_rms_mm"] != pytest.approx(
        nominal.metrics.tip_deflection_rms_mm, rel=1e-3)
