"""A campaign the lab cannot run is refused at creation, the error naming the field."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient

from tests.vsl_lab.campaigns.helpers import impact_campaign, motion_campaign


def _with(body: dict, **changes: object) -> dict:
    return {**body, **changes}


BASE = impact_campaign(4, 0.1, 0.5)
CASES = [
    (_with(BASE, space=[{"field": "speed", "low": 0.1, "high": 0.5}]), "space.0.field",
     "impact_speed_m_s"),
    (_with(BASE, space=[{"field": "impact_speed_m_s", "low": 0.5, "high": 0.1}]),
     "space.0.high", "must be > low"),
    (_with(BASE, space=[{"field": "impact_speed_m_s", "low": 0.0, "high": 0.5, "log": True}]),
     "space.0.low", "log"),
    (_with(BASE, space=[{"field": "impact_speed_m_s", "low": 0.1, "high": 5.0}]),
     "space.0.high", "not a valid value"),
    (_with(BASE, space=[{"field": "covering", "type": "categorical",
                         "choices": ["rigid", "steel"]}]), "space.0.choices", "'steel'"),
    (_with(BASE, objectives=[{"metric": "hic"}]), "objectives.0.metric", "hic15"),
    (_with(BASE, constraints=[{"metric": "hic15", "of": "paired", "max": 1}]),
     "constraints.0.of", "paired_impact"),
    (_with(BASE, paired_impact={"kind": "impact"}), "paired_impact", "motion campaign"),
]


@pytest.mark.parametrize(("body", "path", "says"), CASES)
def test_refused_campaigns_name_the_field(client: TestClient, body: dict, path: str,
                                          says: str) -> None:
    r = client.post("/api/v1/campaigns", json=body)
    assert r.status_code == 422, r.text
    error = r.json()
    assert error["errors"][0]["path"].endswith(path), error
    assert says in error["message"], error
    assert client.get("/api/v1/campaigns").json()["count"] == 0


def test_constraint_needs_one_bound(client: TestClient) -> None:
    body = _with(motion_campaign(2, 0.8), constraints=[{"metric": "hic15"}])
    r = client.post("/api/v1/campaigns", json=body)
    assert r.status_code == 422
    assert "exactly one of max and min" in r.text
