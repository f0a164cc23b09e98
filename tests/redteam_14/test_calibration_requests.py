"""Red team, issue 14: POST /api/v1/calibrations with bodies that select runs oddly.

Oracle: the runs the request names, and what the stored calibration then says it used.
"""

from __future__ import annotations

import pytest

from tests.vsl_lab.conftest import wait_item

API = "/api/v1"
MOTION = {"kind": "motion", "controller": "PD", "target_angle_rad": 0.3, "settle_s": 0.1}


@pytest.fixture
def runs(client):
    """A motion run with samples, then one kept as metrics only (store_series false)."""
    out = []
    for spec in (MOTION, {**MOTION, "store_series": False}):
        r = client.post(f"{API}/queue/items", json=spec)
        assert r.status_code == 201, r.text
        item = wait_item(client, r.json()["id"], timeout_s=120)
        assert item["state"] == "completed", item
        out.append(item["run_id"])
    return client, out


def test_a_filter_skips_runs_that_kept_no_samples(runs):
    """Was a defect: a filter that matches a metrics-only run (store_series false) refuses the whole
    calibration (422 "run N kept no samples"), so `vsl-lab calibrate --filter "kind =
    'motion'"` (the README's form) fails in any lab that ever ran one, and the message does not
    say that "and n_samples > 0" would leave it out. Expected: such runs are not selected (the
    query already keeps only completed motion/excitation runs), or the message names the fix."""
    client, (good, _metrics_only) = runs
    r = client.post(f"{API}/calibrations", json={"filter": "kind = 'motion'",
                                                 "fit": ["coulomb_friction_nm"]})
    assert r.status_code == 201, r.text
    assert r.json()["run_ids"] == [good]


def test_an_empty_run_id_list_is_refused_not_read_as_every_run(runs):
    """Was a defect: "run_ids": [] is taken as no run_ids, so with no filter the calibration selects
    every completed motion run (here it then trips on the metrics-only one and answers a 422
    about the *filter*, which the request did not give). Expected: 422 on run_ids."""
    client, _ = runs
    r = client.post(f"{API}/calibrations", json={"run_ids": [],
                                                 "fit": ["coulomb_friction_nm"]})
    assert r.status_code == 422, r.text
    assert r.json()["errors"][0]["path"] == "run_ids", r.text


def test_a_filter_and_run_ids_together_are_not_silently_half_used(runs):
    """Was a defect: with both, the filter is ignored but stored: the calibration's record says
    filter "kind = 'impact'" for a motion run it never selected. Expected: 422 (one or the
    other), or the record without the unused filter."""
    client, (good, _) = runs
    r = client.post(f"{API}/calibrations", json={"run_ids": [good], "filter": "kind = 'impact'",
                                                 "fit": ["coulomb_friction_nm"]})
    assert r.status_code == 422 or r.json()["filter"] is None, r.text


def test_the_workaround_n_samples_filter_works(runs):
    """HOLDS: adding "and n_samples > 0" leaves the metrics-only run out (the refusal's
    message does not say so)."""
    client, (good, _) = runs
    r = client.post(f"{API}/calibrations", json={"filter": "kind = 'motion' and n_samples > 0",
                                                 "fit": ["coulomb_friction_nm"]})
    assert r.status_code == 201, r.text
    assert r.json()["run_ids"] == [good]
