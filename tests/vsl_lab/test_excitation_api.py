"""Excitation runs through the API: queued, supervised and stored like any motion."""

from __future__ import annotations

import pytest

from tests.vsl_lab.conftest import wait_item
from vsl.safety import SafetyModel

API = "/api/v1"


def test_an_excitation_runs_and_is_stored_with_its_kind(client):
    spec = {"kind": "excitation", "stiffness_levels_n_per_m": [600, 3900], "multisine_s": 1.0,
            "moves_rad": [0.5], "rest_s": 0.2, "settle_s": 0.2, "v_max_rad_s": 0.6}
    r = client.post(f"{API}/queue/items", json=spec)
    assert r.status_code == 201, r.text
    item = wait_item(client, r.json()["id"])
    assert item["state"] == "completed", item
    run = client.get(f"{API}/runs/{item['run_id']}").json()
    assert run["kind"] == "excitation" and run["controller"] == "PD"
    limit = SafetyModel().velocity_limit_rad_s(0.01, 3900.0)  # at the stiffest level
    assert run["peak_speed_rad_s"] <= limit
    series = client.get(f"{API}/runs/{item['run_id']}/series",
                        params={"channels": "k_link_n_per_m"}).json()
    ks = series["data"]["k_link_n_per_m"] if "data" in series else series["channels"]
    assert ks  # the stiffness channel is stored


@pytest.mark.parametrize(("change", "path"), [
    ({"stiffness_levels_n_per_m": [50.0]}, "stiffness_levels_n_per_m.0"),
    ({"stiffness_levels_n_per_m": []}, "stiffness_levels_n_per_m"),
    ({"f_min_hz": 5.0, "f_max_hz": 1.0}, "f_max_hz"),
    ({"moves_rad": [4.0]}, "moves_rad.0"),
    ({"v_max_rad_s": 1.2}, "v_max_rad_s"),  # above eq. (62) at its stiffest level
    ({"multisine_s": 1.0, "moves_rad": [0.5], "rest_s": 0.2, "v_max_rad_s": 1.0},
     "v_max_rad_s"),  # within eq. (62) for the hub, but the predicted tip whips past it
    ({"multisine_s": 30.0, "stiffness_levels_n_per_m": [600] * 8, "rest_s": 10.0,
      "v_max_rad_s": 0.01}, "v_max_rad_s"),  # far longer than a run may last
])
def test_bad_excitations_are_refused_naming_the_field(client, change, path):
    r = client.post(f"{API}/queue/items", json={"kind": "excitation", **change})
    assert r.status_code == 422, r.text
    assert r.json()["errors"][0]["path"] == path, r.json()
    assert client.get(f"{API}/queue/items").json()["count"] == 0
