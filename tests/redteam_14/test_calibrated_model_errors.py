"""Red team, issue 14: a calibration the fit can produce must not turn submissions into 500s.

identify's bounds allow ``hub_radius_m`` down to 0 (``_bounds``: [0, ∞)), and a calibration may
fit it (``FITTABLE``). With such a model active, eq. (62)'s ``SafetyModel.for_rig`` raises the
core's ``InvalidParameter`` (m_rot_kg < 0) outside the interlock's ``try``, which no exception
handler maps, so every motion submission answers 500.
"""

from __future__ import annotations

from dataclasses import replace

from fastapi.testclient import TestClient

from vsl.params import RigParams
from vsl.twin import RigModel
from vsl_lab.db.models import Calibration

API = "/api/v1"


def _activate(client, model: RigModel) -> int | None:
    factory = client.app.state.lab.factory
    with factory.begin() as s:  # a completed calibration as run_job stores a fit's result
        cal = Calibration(created_by="redteam", status="completed", run_ids=[1],
                          fit=["hub_radius_m"], result={"estimates": {}}, active=False,
                          model=model.to_dict())
        s.add(cal)
        s.flush()
        cal_id = int(cal.id)
    r = client.post(f"{API}/calibrations/{cal_id}/activate")
    assert r.status_code in (200, 409), r.text  # 409: refused as not a physical arm (d918ac7)
    return cal_id if r.status_code == 200 else None


def test_a_zero_hub_radius_calibration_gives_a_clear_answer_not_a_500(client):
    """FIXED in d918ac7 (failed before).
    POST /queue/items with a motion answers 500 ("m_rot_kg must be ≥ 0") once a
    calibration with hub_radius_m = 0 (the fit's lower bound) is active. Expected: a 4xx that
    says the active calibration cannot be used (or the calibration refused at activation).
    Fixed by the lead in d918ac7 (activation answers 409 naming the tip masses; passes since)."""
    _activate(client, RigModel(replace(RigParams(), hub_radius_m=0.0)))
    plain = TestClient(client.app, raise_server_exceptions=False)  # the answer a client gets
    plain.headers.update(client.headers)
    r = plain.post(f"{API}/queue/items", json={"kind": "motion", "controller": "PD"})
    assert r.status_code < 500, (r.status_code, r.text)
