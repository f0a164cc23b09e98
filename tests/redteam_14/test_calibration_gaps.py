"""Red team, issue 14: a calibration of a bridged-rig run that lost sample frames.

Real processes: a rig emulator that drops every 4th samples frame (``--drop-every 4``) and a
server bridged to it. The run ends with gaps (recorded on the run); its samples no longer line
up with its commands, so it cannot be re-simulated. Oracle: the run's own ``gaps``.
"""

from __future__ import annotations

from tests.vsl_lab.conftest import wait_item
from tests.vsl_lab.test_bridge import bridged_pair

API = "/api/v1"


def test_a_run_with_gaps_is_refused_by_name_or_fitted(tmp_path):
    """Was a defect if the calibration is accepted and then fails in the worker with the generic
    "the starting model diverges or the runs do not match their experiments" that does not
    name the run or its gaps. Expected: 422 at creation naming the run and its lost samples
    (like store_series false), or a completed fit."""
    with bridged_pair(tmp_path, "--drop-every", "4") as c:
        item = c.post(f"{API}/queue/items", json={"kind": "motion", "controller": "PD"}).json()
        run = c.get(f"{API}/runs/{wait_item(c, item['id'], timeout_s=120)['run_id']}").json()
        assert run["gaps"], run  # the premise: frames were lost
        r = c.post(f"{API}/calibrations", json={"run_ids": [run["id"]],
                                                "fit": ["coulomb_friction_nm"]})
        if r.status_code == 422:
            assert str(run["id"]) in r.text and ("gap" in r.text or "lost" in r.text), r.text
            return
        assert r.status_code == 201, r.text
        cal = r.json()
        wait_item(c, cal["item_id"], timeout_s=180)
        cal = c.get(f"{API}/calibrations/{cal['id']}").json()
        assert cal["status"] == "completed" or (
            str(run["id"]) in (cal["error"] or "") and "gap" in (cal["error"] or "")), \
            (run["status"], cal["status"], cal["error"])
