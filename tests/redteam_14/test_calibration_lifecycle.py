"""Red team, issue 14: a calibration's row must follow its queue item to the end.

Oracle: the queue item's state, read through the API. A calibration whose item ended
(cancelled, cleared, interrupted) must not keep saying "queued" or "running" for ever.
"""

from __future__ import annotations

from dataclasses import replace

import pytest
from sqlalchemy import update

from tests.vsl_lab.conftest import wait_item
from vsl.params import RigParams
from vsl.twin import RigModel
from vsl_lab.db.models import Calibration, QueueItem
from vsl_lab.services.recovery import recover_interrupted

API = "/api/v1"
SHORT_MOTION = {"kind": "motion", "controller": "PD", "target_angle_rad": 0.3,
                "settle_s": 0.1}


@pytest.fixture
def queued_calibration(client):
    """A completed motion run, the queue paused, a calibration of it queued."""
    r = client.post(f"{API}/queue/items", json=SHORT_MOTION)
    assert r.status_code == 201, r.text
    done = wait_item(client, r.json()["id"], timeout_s=120)
    assert done["state"] == "completed", done
    assert client.post(f"{API}/queue/pause").status_code == 200
    r = client.post(f"{API}/calibrations", json={"run_ids": [done["run_id"]],
                                                 "fit": ["coulomb_friction_nm"]})
    assert r.status_code == 201, r.text
    return client, r.json()


def test_a_cancelled_calibration_item_ends_its_calibration(queued_calibration):
    """FIXED in d918ac7 (failed before).
    cancelling a queued calibration's item (POST /queue/items/{id}/cancel) leaves the
    calibration "queued" for ever (queue.cancel knows nothing of calibrations)."""
    client, cal = queued_calibration
    r = client.post(f"{API}/queue/items/{cal['item_id']}/cancel")
    assert r.status_code == 200, r.text
    assert client.get(f"{API}/queue/items/{cal['item_id']}").json()["state"] == "cancelled"
    status = client.get(f"{API}/calibrations/{cal['id']}").json()["status"]
    assert status == "cancelled", status


def test_clearing_the_queue_ends_a_queued_calibration(queued_calibration):
    """FIXED in d918ac7 (failed before).
    POST /queue/clear cancels the item but the calibration stays "queued"."""
    client, cal = queued_calibration
    assert client.post(f"{API}/queue/clear").status_code == 200
    assert client.get(f"{API}/queue/items/{cal['item_id']}").json()["state"] == "cancelled"
    status = client.get(f"{API}/calibrations/{cal['id']}").json()["status"]
    assert status == "cancelled", status


def test_a_calibration_whose_worker_died_does_not_stay_running(queued_calibration):
    """FIXED in d918ac7 (failed before).
    a worker killed mid-calibration leaves its item running with a dead owner;
    recover_interrupted marks the item "interrupted" but the calibration row stays "running".
    (The death is staged in the database as run_job's first transaction and a vanished worker
    leave it: item running with no live owner, calibration running.)"""
    client, cal = queued_calibration
    factory = client.app.state.lab.factory
    with factory.begin() as s:
        s.execute(update(QueueItem).where(QueueItem.id == cal["item_id"])
                  .values(state="running", position=None, worker_id=None))
        s.execute(update(Calibration).where(Calibration.id == cal["id"])
                  .values(status="running"))
    assert recover_interrupted(factory) == 1
    assert client.get(f"{API}/queue/items/{cal['item_id']}").json()["state"] == "interrupted"
    status = client.get(f"{API}/calibrations/{cal['id']}").json()["status"]
    assert status not in ("queued", "running"), status


def test_an_active_short_link_calibration_loosens_an_impacts_supervisor(client):
    """FIXED in d918ac7 (failed before; safety, end to end).
    with a completed calibration whose model has
    total_length_m = 0.25 made active through the API, an impact test at 0.31 m/s passes the
    interlock and is sent to the rig with speed_limit_rad_s 1.302 rad/s instead of the
    nominal 1.05 rad/s (+24 %; see
    test_impact_supervisor_loosened). Fixed by the lead in d918ac7: the interlock now refuses
    it against the nominal limit (passes since). The row is written as run_job would write
    a fit's result, since no honest fit of these runs gives that length; activation and the
    run are real."""
    model = RigModel(replace(RigParams(), total_length_m=0.25))
    factory = client.app.state.lab.factory
    with factory.begin() as s:
        cal = Calibration(created_by="redteam", status="completed", run_ids=[1],
                          fit=["total_length_m"], result={"estimates": {}}, active=False,
                          model=model.to_dict())
        s.add(cal)
        s.flush()
        cal_id = cal.id
    r = client.post(f"{API}/calibrations/{cal_id}/activate")
    assert r.status_code == 200, r.text
    r = client.post(f"{API}/queue/items", json={"kind": "impact", "impact_speed_m_s": 0.31})
    if r.status_code == 422:  # safe too: refused against the nominal arm's limit (d918ac7)
        assert "1.0500 rad/s" in r.text, r.text
        return
    assert r.status_code == 201, r.text
    done = wait_item(client, r.json()["id"], timeout_s=120)
    run = client.get(f"{API}/runs/{done['run_id']}").json()
    limit = run["metrics_extra"]["speed_limit_rad_s"]
    assert run["calibration_id"] == cal_id
    assert limit <= 0.31 / RigParams().total_length_m * (1 + 0.05) + 1e-9, limit
