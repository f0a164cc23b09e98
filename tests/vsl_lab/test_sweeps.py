"""Sweeps over the API: values at the step's precision (checked with decimal arithmetic), bad
sweeps refused naming the field, and a swept run found by an exact filter."""

from __future__ import annotations

import random
from decimal import Decimal

import pytest
from fastapi.testclient import TestClient

from tests.vsl_lab.conftest import make_token, wait_item

EXPAND = "/api/v1/sweeps/expand"
IMPACT = {"kind": "impact", "store_series": False}


def _sweep(field: str, start: float, stop: float, step: float, base: dict | None = None
           ) -> dict:
    return {"base": base or IMPACT, "field": field, "start": start, "stop": stop, "step": step}


def test_values_are_rounded_to_the_step(client: TestClient) -> None:
    r = client.post(EXPAND, json=_sweep("impact_speed_m_s", 0.1, 0.5, 0.1))
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["values"] == [0.1, 0.2, 0.3, 0.4, 0.5] and body["count"] == 5
    assert [it["impact_speed_m_s"] for it in body["items"]] == body["values"]
    assert all(it["kind"] == "impact" and it["store_series"] is False for it in body["items"])


def test_random_sweeps_match_decimal_arithmetic(client: TestClient) -> None:
    rng = random.Random(5)
    for _ in range(60):
        digits = rng.randint(0, 4)
        step = Decimal(rng.randint(1, 40)) / Decimal(10) ** digits
        start = Decimal(rng.randint(1, 300)) / Decimal(10) ** rng.randint(0, 4)
        n = rng.randint(2, 30)
        stop = start + step * (n - 1) + step * rng.choice([Decimal(0), Decimal("0.3")])
        down = rng.random() < 0.5
        if down:
            start, stop, step = stop, start, -step
        spec = _sweep("settle_s", float(start), float(stop), float(step), {"kind": "motion"})
        expected = [float(start + i * step) for i in range(n)]
        if max(expected) > 60 or min(expected) < 0:  # settle_s is in [0, 60]
            continue
        r = client.post(EXPAND, json=spec)
        assert r.status_code == 200, (spec, r.text)
        assert r.json()["values"] == expected, spec


@pytest.mark.parametrize("sweep, path, says", [
    (_sweep("impact_speed_m_s", 0.1, 0.5, 0), "step", "must not be 0"),
    (_sweep("impact_speed_m_s", 0.1, 0.5, -0.1), "step", "use 0.1"),
    (_sweep("impact_speed_m_s", 0.5, 0.1, 0.1), "step", "use -0.1"),
    (_sweep("impact_speed_m_s", 0.3, 0.3, 0.1), "stop", "two or more"),
    (_sweep("impact_speed_m_s", 0.1, 0.5, 1.0), "step", "smaller step"),
    (_sweep("impact_speed_m_s", 0.01, 1.0, 1e-6), "step", "more than 1000"),
    (_sweep("impact_speed_m_s", 0.5, 1.5, 0.1), "stop", "impact_speed_m_s = 1.1"),
    (_sweep("impact_speed_m_s", 0.0, 0.5, 0.1), "start", "impact_speed_m_s = 0"),
    (_sweep("colour", 0.1, 0.5, 0.1), "field", "impact_speed_m_s"),
    (_sweep("covering", 0.1, 0.5, 0.1), "field", "sweep one of"),
    (_sweep("seed", 1, 5, 0.5), "step", "whole numbers"),
    (_sweep("target_angle_rad", -1, 1, 0.5, {"kind": "motion"}), "start", "0 rad move"),
])
def test_bad_sweeps_name_the_field(client: TestClient, sweep: dict, path: str,
                                   says: str) -> None:
    r = client.post(EXPAND, json=sweep)
    assert r.status_code == 422, r.text
    assert r.json()["errors"][0]["path"] == path
    assert says in r.json()["message"], r.json()


@pytest.mark.parametrize("missing", ["start", "stop", "step", "field"])
def test_empty_fields_are_refused(client: TestClient, missing: str) -> None:
    sweep = _sweep("impact_speed_m_s", 0.1, 0.5, 0.1)
    del sweep[missing]
    r = client.post(EXPAND, json=sweep)
    assert r.status_code == 422 and r.json()["errors"][0]["path"] == missing
    r = client.post(EXPAND, json={**_sweep("impact_speed_m_s", 0.1, 0.5, 0.1), missing: ""})
    assert r.status_code == 422 and r.json()["errors"][0]["path"] == missing


def test_a_swept_speed_is_found_by_an_exact_filter(client: TestClient) -> None:
    viewer = make_token(client, "viewer")
    expanded = client.post(EXPAND, json=_sweep("impact_speed_m_s", 0.1, 0.5, 0.1),
                           headers={"Authorization": f"Bearer {viewer}"})
    assert expanded.status_code == 200  # a viewer may preview
    r = client.post("/api/v1/queue/batch", json={"items": expanded.json()["items"]})
    assert r.status_code == 201, r.text
    for it in r.json()["items"]:
        assert wait_item(client, it["id"])["state"] == "completed"
    found = client.get("/api/v1/runs", params={"filter": "impact_speed_m_s = 0.3"}).json()
    assert found["count"] == 1 and found["items"][0]["impact_speed_m_s"] == 0.3
