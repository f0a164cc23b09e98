"""A motion calibration by output error (issue 23 item 1): ``method = output_error`` through the
API fits the open-loop plant to the runs' recorded torque in the worker, and says so.

Oracle: the plant the excitation runs were made on (Coulomb friction 0.035 N·m, viscous
0.01 N·m·s/rad asked in their specs; the fit starts from the defaults 0.02 and 0.01).
"""

from __future__ import annotations

import pytest

from tests.vsl_lab.test_calibrations import API, _calibrate, _excite


def test_an_output_error_calibration_recovers_the_plant_and_records_its_method(client):
    _excite(client, [[600.0], [3900.0]])
    cal = _calibrate(client, filter="kind = 'excitation'", method="output_error",
                     fit=["coulomb_friction_nm", "viscous_friction_nms_per_rad"],
                     holdout_run_ids=[])
    assert cal["status"] == "completed", cal["error"]
    assert cal["kind"] == "motion" and cal["method"] == "output_error"
    res = cal["result"]
    assert res["method"] == "output_error"
    assert res["channels"] == ["q1_rad", "q1_dot_rad_s", "tip_deflection_m"]  # torque: input
    assert res["estimates"]["coulomb_friction_nm"] == pytest.approx(0.035, rel=0.03)
    assert res["estimates"]["viscous_friction_nms_per_rad"] == pytest.approx(0.01, rel=0.03)
    listed = client.get(f"{API}/calibrations").json()["items"]
    assert [c["method"] for c in listed] == ["output_error"]


def test_without_a_method_observer_runs_get_output_error_and_pd_runs_closed_loop(client):
    """The unbiased method by default where the closed loop is biased (runs recorded under an
    ESO controller), the faster one where it is not (PD); the choice is recorded."""
    from tests.vsl_lab.test_calibrations import EXCITE

    pd = _excite(client, [[600.0]])
    r = client.post(f"{API}/queue/items", json={**EXCITE, "controller": "PDESODF",
                                                "stiffness_levels_n_per_m": [3900.0]})
    assert r.status_code == 201, r.text
    from tests.vsl_lab.conftest import wait_item

    eso = wait_item(client, r.json()["id"], timeout_s=120)["run_id"]
    fit = ["coulomb_friction_nm"]
    for runs, expected in (([pd[0]], "closed_loop"), ([eso], "output_error"),
                           ([pd[0], eso], "output_error")):
        made = client.post(f"{API}/calibrations", json={"run_ids": runs, "fit": fit,
                                                        "holdout_run_ids": []})
        assert made.status_code == 201, made.text
        assert made.json()["method"] == expected, (runs, made.json())
    explicit = client.post(f"{API}/calibrations", json={"run_ids": [eso], "fit": fit,
                                                        "holdout_run_ids": [],
                                                        "method": "closed_loop"})
    assert explicit.json()["method"] == "closed_loop"  # asked for: kept
    client.post(f"{API}/queue/abort")
