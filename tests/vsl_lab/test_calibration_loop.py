"""The whole loop on real processes: a rig emulator playing hidden parameters, a lab server
bridged to it over TCP, excitation runs, `vsl-lab calibrate` from the CLI, and the activated
calibration changing what the interlock allows.

The oracle is the emulator's hidden truth (never sent to the lab): the lab sees only what the
emulated sensors record.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import pytest

from tests.vsl_lab.conftest import ADMIN, ROOT, wait_item
from tests.vsl_lab.rig_peers import Emulator, bridged_server
from vsl.params import RigParams
from vsl.safety import SafetyModel
from vsl.stiffness import link_stiffness_from_pressure

API = "/api/v1"
TRUTH = {"params": {"payload_mass_kg": 0.1, "link_damping_nms_per_rad": 0.0152},
         "imperfections": {"coulomb_friction_nm": 0.03, "viscous_friction_nms_per_rad": 0.015}}


@pytest.fixture
def hidden_rig(tmp_path):
    truth = tmp_path / "truth.json"
    truth.write_text(json.dumps(TRUTH))
    emu = Emulator(tmp_path / "emulator.log", None, "--truth", str(truth))
    emu.start()
    srv = bridged_server(tmp_path, emu.port)
    yield srv
    srv.stop()
    emu.stop()


def test_excite_calibrate_activate_on_a_rig_with_hidden_parameters(hidden_rig):
    with hidden_rig.client() as c:
        limit_before = c.get(f"{API}/rig").json()["velocity_limit_rad_s"]
        r = c.post(f"{API}/queue/batch", json={"items": [
            {"kind": "excitation", "stiffness_levels_n_per_m": [k], "multisine_s": 2.0,
             "rest_s": 0.3, "settle_s": 0.3, "v_max_rad_s": 0.7, "seed": i}
            for i, k in enumerate((300.0, 1200.0, 3900.0))]})
        assert r.status_code == 201, r.text
        for item in r.json()["items"]:
            done = wait_item(c, item["id"], timeout_s=120)
            assert done["state"] == "completed", done

    out = subprocess.run(
        [sys.executable, "-m", "vsl_lab.cli", "calibrate", "--filter", "kind = 'excitation'",
         "--activate", "--url", hidden_rig.url],
        env={**os.environ, "VSL_LAB_TOKEN": ADMIN}, cwd=ROOT, capture_output=True, text=True,
        timeout=300)
    assert out.returncode == 0, out.stderr
    assert "is now the rig's model" in out.stdout and "payload_mass_kg" in out.stdout

    with hidden_rig.client() as c:
        listed = c.get(f"{API}/calibrations").json()
        cal = listed["items"][0]
        assert listed["active_id"] == cal["id"] and cal["status"] == "completed"
        est, err = cal["result"]["estimates"], cal["result"]["stderr"]
        truth = {**TRUTH["params"], **TRUTH["imperfections"]}
        for name, value in truth.items():
            assert abs(est[name] - value) < 0.03 * value, (name, est[name], value)
            assert abs(est[name] - value) < 3.5 * err[name], (name, est[name], value, err[name])

        # eq. (62) with the heavier payload the calibration found allows less speed
        time.sleep(1.1)  # the model cache
        limit_after = c.get(f"{API}/rig").json()["velocity_limit_rad_s"]
        assert limit_after < limit_before
        k0 = float(link_stiffness_from_pressure(0.0))
        calibrated = RigParams(payload_mass_kg=est["payload_mass_kg"],
                               link_damping_nms_per_rad=est["link_damping_nms_per_rad"])
        expected = SafetyModel.for_rig(calibrated).velocity_limit_rad_s(0.01, k0)
        speed = 0.5 * (expected + SafetyModel().velocity_limit_rad_s(0.01, k0))
        r = c.post(f"{API}/queue/items", json={"kind": "motion", "v_max_rad_s": speed})
        assert r.status_code == 422, r.text  # allowed by the nominal model, not by the rig's
        assert f"calibration {cal['id']}" in r.json()["message"]
        assert f"{expected:.4f}" in r.json()["message"]
        item = c.post(f"{API}/queue/items", json={"kind": "motion", "v_max_rad_s": 0.9}).json()
        run_id = wait_item(c, item["id"], timeout_s=120)["run_id"]
        assert c.get(f"{API}/runs/{run_id}").json()["calibration_id"] == cal["id"]
