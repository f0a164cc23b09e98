"""A calibration says when it is wrong (issue 23): its lack-of-fit verdict and held-out score,
and activation refuses one that fails either unless forced (then audited).

Oracles: the plant each run was made on (the simulated rig runs each spec's imperfections).
A model fitted to a run with Coulomb friction 0.035 N·m must predict a run of the nominal
plant (0.02) worse than the nominal model does; a fit that cannot free the viscous friction
the runs were made with (5× the nominal) cannot explain them.
"""

from __future__ import annotations

from tests.vsl_lab.test_calibrations import EXCITE, _calibrate, _excite, wait_item

API = "/api/v1"
NOMINAL_PLANT = {"strain_gauge_noise_m": 0.0}


def _run(client, imperfections: dict, seed: int) -> int:
    r = client.post(f"{API}/queue/items", json={
        **EXCITE, "stiffness_levels_n_per_m": [1200.0], "seed": seed,
        "imperfections": imperfections})
    assert r.status_code == 201, r.text
    done = wait_item(client, r.json()["id"], timeout_s=120)
    assert done["state"] == "completed", done
    return int(done["run_id"])


def test_a_model_worse_than_nominal_on_held_out_runs_needs_force(client):
    fitted = _excite(client, [[600.0]])[0]  # Coulomb 0.035 (EXCITE)
    held = _run(client, NOMINAL_PLANT, seed=5)  # the nominal plant
    cal = _calibrate(client, run_ids=[fitted, held], fit=["coulomb_friction_nm"])
    assert cal["holdout_run_ids"] == [held] and cal["fit_run_ids"] == [fitted]  # the default
    result = cal["result"]
    assert abs(result["estimates"]["coulomb_friction_nm"] - 0.035) < 0.01 * 0.035
    assert result["lack_of_fit"] is False, result["warnings"]
    hold = result["holdout"]
    assert hold["run_ids"] == [held] and hold["worse_than_nominal"] is True
    assert "torque_nm" in hold["worse_channels"]
    assert hold["rms_calibrated"]["torque_nm"] > 10 * hold["rms_nominal"]["torque_nm"]
    assert cal["activation_problems"] and "worse than the nominal" in \
        cal["activation_problems"][0]

    r = client.post(f"{API}/calibrations/{cal['id']}/activate")
    assert r.status_code == 409, r.text
    message = r.json()["message"]
    assert f"held-out run(s) [{held}]" in message and "torque_nm" in message
    assert "?force=true" in message
    assert client.get(f"{API}/calibrations").json()["active_id"] is None

    r = client.post(f"{API}/calibrations/{cal['id']}/activate", params={"force": "true"})
    assert r.status_code == 200 and r.json()["active"] is True
    audit = client.get(f"{API}/audit", params={"action": "calibration_activate"}).json()
    assert audit["items"][0]["detail"]["forced"] is True
    assert "worse than the nominal" in audit["items"][0]["detail"]["overridden"][0]


def test_a_lack_of_fit_is_reported_and_refuses_activation(client):
    run = _run(client, {**NOMINAL_PLANT, "viscous_friction_nms_per_rad": 0.05}, seed=6)
    r = client.post(f"{API}/calibrations", json={"run_ids": [run], "holdout_run_ids": [run]})
    assert r.status_code == 422 and r.json()["errors"][0]["path"] == "holdout_run_ids"
    r = client.post(f"{API}/calibrations", json={"run_ids": [run], "holdout_run_ids": [9999]})
    assert r.status_code == 422 and r.json()["errors"][0]["path"] == "holdout_run_ids"

    cal = _calibrate(client, run_ids=[run], fit=["coulomb_friction_nm"])
    result = cal["result"]
    assert cal["holdout_run_ids"] == [] and result["holdout"] is None  # one run: none held
    assert result["lack_of_fit"] is True
    bad = [c for c, v in result["noise_ratio"].items() if v is not None and v > 2]
    assert bad and any(w.startswith(f"lack of fit on {bad[0]}") for w in result["warnings"])
    assert "RMS(measured − model) / σ > 2" in result["lack_of_fit_test"]
    r = client.post(f"{API}/calibrations/{cal['id']}/activate")
    assert r.status_code == 409 and "lack of fit" in r.json()["message"]
    assert bad[0] in r.json()["message"]
