"""Each lab owns its view of the active calibration: two labs in one process (two databases,
as tests and an embedding application have) check submissions with their own calibration,
never the other's."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from tests.vsl_lab.conftest import ADMIN, auth
from vsl.params import RigParams
from vsl.safety import SafetyModel
from vsl.stiffness import link_stiffness_from_pressure
from vsl.twin import RigModel
from vsl_lab.api.app import create_app
from vsl_lab.db.models import Calibration, utcnow
from vsl_lab.rig.base import RigLimits
from vsl_lab.settings import Settings
from vsl_lab.specs import MotionSpec

K0 = float(link_stiffness_from_pressure(0.0))
HEAVY = RigModel(replace(RigParams(), payload_mass_kg=0.12))
"""A heavier payload than Table 1's: eq. (62) allows a lower hub speed."""


def _settings(path: Path) -> Settings:
    return Settings(database_url=f"sqlite:///{path}", viewer_enabled=False,
                    bootstrap_token=ADMIN)


def _activate(client: TestClient, model: RigModel) -> int:
    """An active calibration with ``model``, written straight to this lab's database."""
    lab = client.app.state.lab  # type: ignore[attr-defined]
    with lab.factory.begin() as session:
        cal = Calibration(created_by="test", status="completed", run_ids=[], fit=[],
                          model=model.to_dict(), active=True, activated_at=utcnow(),
                          activated_by="test")
        session.add(cal)
        session.flush()
        return int(cal.id)


@pytest.mark.safety
def test_two_labs_in_one_process_check_with_their_own_calibration(tmp_path):
    nominal = SafetyModel().velocity_limit_rad_s(0.01, K0)
    heavy = SafetyModel.for_rig(HEAVY.params).velocity_limit_rad_s(0.01, K0)
    assert heavy < 0.9 * nominal  # the closed form: the calibration tightens eq. (62)
    v = round(0.5 * (heavy + nominal), 3)  # above the heavy arm's limit, below the nominal
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    with TestClient(create_app(_settings(tmp_path / "a" / "lab.sqlite3"), role="api")) as a, \
            TestClient(create_app(_settings(tmp_path / "b" / "lab.sqlite3"), role="api")) as b:
        a.headers.update(auth(ADMIN))
        b.headers.update(auth(ADMIN))
        cal_id = _activate(a, HEAVY)  # lab A's calibration; lab B has none
        k_min = RigLimits().k_min_n_per_m  # the rig's status: eq. (62) at its softest link
        assert a.get("/api/v1/rig").json()["velocity_limit_rad_s"] == pytest.approx(
            SafetyModel.for_rig(HEAVY.params).velocity_limit_rad_s(0.01, k_min))
        assert b.get("/api/v1/rig").json()["velocity_limit_rad_s"] == pytest.approx(
            SafetyModel().velocity_limit_rad_s(0.01, k_min))
        spec = MotionSpec(v_max_rad_s=v).model_dump(mode="json")
        refused = a.post("/api/v1/queue/items", json=spec)
        assert refused.status_code == 422, refused.text
        assert f"calibration {cal_id}" in refused.text and "v_max_rad_s" in refused.text
        accepted = b.post("/api/v1/queue/items", json=spec)
        assert accepted.status_code == 201, accepted.text
        assert a.app.state.lab.models().calibration_id == cal_id  # type: ignore[attr-defined]
        assert b.app.state.lab.models().calibration_id is None  # type: ignore[attr-defined]
