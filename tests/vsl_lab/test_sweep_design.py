"""Designs of several factors (issue 21 item 7): a grid crosses ranges and lists, random and
Latin hypercube samples stay within bounds (one sample per stratum for the hypercube), and the
dry run's count, planned durations and per-cell interlock verdicts match what planning each
move with the core and submitting each cell on its own give — with nothing queued."""

from __future__ import annotations

import itertools
import math

import pytest
from fastapi.testclient import TestClient

from vsl.planning import plan_rest_to_rest

API = "/api/v1"
MOTION = {"kind": "motion", "stiffness_mode": "constant", "target_angle_rad": 1.0}


def _preview(client: TestClient, design: dict) -> dict:
    r = client.post(f"{API}/sweeps/preview", json=design)
    assert r.status_code == 200, r.text
    return r.json()


def test_a_grid_crosses_a_range_and_a_list(client: TestClient) -> None:
    x = _preview(client, {"base": {"kind": "impact"}, "factors": [
        {"field": "impact_speed_m_s", "start": 0.1, "stop": 0.3, "step": 0.1},
        {"field": "force_threshold_n", "values": [2, 5]}]})
    expected = list(itertools.product([0.1, 0.2, 0.3], [2.0, 5.0]))
    assert x["count"] == 6 and x["fields"] == ["impact_speed_m_s", "force_threshold_n"]
    assert [tuple(p) for p in x["points"]] == expected
    assert [(it["impact_speed_m_s"], it["force_threshold_n"]) for it in x["items"]] == expected
    assert all(it["kind"] == "impact" and it["covering"] == "rigid" for it in x["items"])


@pytest.mark.parametrize("method", ["lhs", "random"])
def test_samples_stay_within_bounds_and_are_seeded(client: TestClient, method: str) -> None:
    n = 40
    bounds = {"impact_speed_m_s": (0.1, 0.5), "force_threshold_n": (2.0, 20.0)}
    design = {"base": {"kind": "impact"}, "method": method, "samples": n, "seed": 7,
              "factors": [{"field": f, "low": lo, "high": hi} for f, (lo, hi) in bounds.items()]}
    r = client.post(f"{API}/sweeps/preview", params={}, json=design)
    assert r.status_code == 200, r.text
    x = r.json()
    assert x["count"] == n
    for k, (lo, hi) in enumerate(bounds.values()):
        column = [p[k] for p in x["points"]]
        assert all(lo <= v <= hi for v in column)
        if method == "lhs":  # one point in each of the n strata of every factor
            strata = sorted(min(n - 1, math.floor((v - lo) / (hi - lo) * n)) for v in column)
            assert strata == list(range(n))
    again = client.post(f"{API}/sweeps/preview", json=design).json()
    assert again["points"] == x["points"]
    other = client.post(f"{API}/sweeps/preview", json={**design, "seed": 8}).json()
    assert other["points"] != x["points"]


def test_the_dry_run_predicts_the_submissions_and_queues_nothing(client: TestClient) -> None:
    """stiffness × speed, 2 × 2: the verdicts are those of submitting each cell alone."""
    design = {"base": MOTION, "factors": [
        {"field": "k_constant_n_per_m", "values": [300, 3900]},
        {"field": "v_max_rad_s", "values": [0.5, 2.5]}]}
    assert client.post(f"{API}/queue/pause").status_code == 200
    before = client.get(f"{API}/queue/items").json()["count"]
    x = _preview(client, design)
    assert client.get(f"{API}/queue/items").json()["count"] == before  # nothing queued
    assert x["count"] == 4 and len(x["cells"]) == 4
    durations = []
    for cell, item in zip(x["cells"], x["items"], strict=True):
        tr = plan_rest_to_rest(1.0, item["v_max_rad_s"], item["a_max_rad_s2"],
                               item["j_max_rad_s3"])
        durations.append(tr.duration_s + item["settle_s"])
        assert cell["duration_s"] == pytest.approx(durations[-1], rel=1e-9)
        alone = client.post(f"{API}/queue/items", json=item)
        assert cell["accepted"] == (alone.status_code == 201), (cell, alone.text)
        if not cell["accepted"]:
            assert cell["errors"][0]["path"] == f"items.{cell['index']}.v_max_rad_s"
            assert cell["errors"][0]["message"] == alone.json()["errors"][0]["message"]
    assert x["total_duration_s"] == pytest.approx(sum(durations), rel=1e-9)
    assert 0 < x["refused"] < 4  # the stiff, fast cell is refused, the slow ones are not
    assert x["refused"] == sum(not c["accepted"] for c in x["cells"])
    client.post(f"{API}/queue/clear")
    client.post(f"{API}/queue/resume")


def test_an_impact_cell_lasts_its_record(client: TestClient) -> None:
    x = _preview(client, {"base": {"kind": "impact"}, "factors": [
        {"field": "record_s", "values": [0.2, 0.3]}]})
    assert [c["duration_s"] for c in x["cells"]] == [0.2, 0.3]
    assert x["total_duration_s"] == pytest.approx(0.5)


@pytest.mark.parametrize("design, path, says", [
    ({"factors": [{"field": "psi", "values": [1]}]}, "factors.0.field", "not a number"),
    ({"factors": [{"field": "seed", "values": [1]}, {"field": "seed", "values": [2]}]},
     "factors.1.field", "varied twice"),
    ({"factors": [{"field": "impact_speed_m_s", "start": 0.1, "stop": 0.5, "step": 0}]},
     "factors.0.step", "must not be 0"),
    ({"factors": [{"field": "impact_speed_m_s"}]}, "factors.0.step", "a list (values) or"),
    ({"method": "lhs", "samples": 4, "factors": [{"field": "seed", "values": [1]}]},
     "factors.0.high", "low < high"),
    ({"method": "random", "factors": [{"field": "seed", "low": 0, "high": 9}]}, "samples",
     "needs samples"),
    ({"factors": [{"field": "impact_speed_m_s", "values": [2.0]}]}, "factors.0",
     "cell 1 of the design"),
    ({"factors": [{"field": "seed", "start": 0, "stop": 99, "step": 1},
                  {"field": "record_s", "start": 0.1, "stop": 0.5, "step": 0.01}]},
     "factors", "100 seed × 41 record_s = 4100 cells"),
])
def test_bad_designs_name_the_factor(client: TestClient, design: dict, path: str,
                                     says: str) -> None:
    r = client.post(f"{API}/sweeps/preview", json={"base": {"kind": "impact"}, **design})
    assert r.status_code == 422, r.text
    assert r.json()["errors"][0]["path"] == path
    assert says in r.json()["message"], r.json()["message"]
