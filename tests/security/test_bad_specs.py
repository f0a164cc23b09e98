"""A catalogue of bad experiment specs: each gets a 422 that names the field; nothing is stored."""

import json
import sqlite3
from pathlib import Path

import pytest

API = "/api/v1"
CATALOGUE = [
    ({"kind": "motion", "v_max_rad_s": 0}, "v_max_rad_s"),
    ({"kind": "motion", "v_max_rad_s": -1e308}, "v_max_rad_s"),
    ({"kind": "motion", "a_max_rad_s2": 1e308}, "a_max_rad_s2"),
    ({"kind": "motion", "j_max_rad_s3": "1"}, None),  # a numeric string is coerced: accepted
    ({"kind": "motion", "j_max_rad_s3": [1]}, "j_max_rad_s3"),
    ({"kind": "motion", "target_angle_rad": 1e12}, "target_angle_rad"),
    ({"kind": "motion", "controller": "LQR"}, "controller"),
    ({"kind": "motion", "controller": None}, "controller"),
    ({"kind": "motion", "stiffness_mode": "soft"}, "stiffness_mode"),
    ({"kind": "motion", "k_min_n_per_m": 10.0}, "k_min_n_per_m"),
    ({"kind": "motion", "k_max_n_per_m": 1e9}, "k_max_n_per_m"),
    ({"kind": "motion", "k_min_n_per_m": 3000.0, "k_max_n_per_m": 2000.0}, "k_max_n_per_m"),
    ({"kind": "motion", "seed": -1}, "seed"),
    ({"kind": "motion", "seed": 2**70}, "seed"),
    ({"kind": "motion", "seed": 1.5}, "seed"),
    ({"kind": "motion", "settle_s": 1e6}, "settle_s"),
    ({"kind": "motion", "gains": {"alpha1": -2}}, "gains.alpha1"),
    ({"kind": "motion", "gains": {"eso_gains": [1, 2]}}, "gains.eso_gains"),
    ({"kind": "motion", "gains": {"eso_discretization": "tustin"}}, "gains.eso_discretization"),
    ({"kind": "motion", "imperfections": {"encoder_counts_per_rev": -5}},
     "imperfections.encoder_counts_per_rev"),
    ({"kind": "motion", "realtime": "yes please"}, "realtime"),
    ({"kind": "impact", "impact_speed_m_s": 0}, "impact_speed_m_s"),
    ({"kind": "impact", "covering": 3}, "covering"),
    ({"kind": "impact", "record_s": 0.001}, "record_s"),
    ({"kind": "impact", "contact": {"stiffness": -1, "exponent": 1.5, "restitution": 0.5}},
     "contact.stiffness"),
    ({"kind": "impact", "extra_field": 1}, "extra_field"),
    ({}, "body"),
    ([], "body"),
    ("motion", "body"),
]
RAW = [
    '{"kind": "motion", "v_max_rad_s": NaN}',
    '{"kind": "motion", "v_max_rad_s": Infinity}',
    '{"kind": "motion", "v_max_rad_s": -Infinity}',
    '{"kind": "motion", "v_max_rad_s": 1e999}',
    '{"kind": "motion"',
    "not json at all",
    '{"kind": "motion", "gains": ' + '{"kp": ' * 200 + "1" + "}" * 200 + "}",
]


def _counts(settings):
    con = sqlite3.connect(settings.sqlite_path)
    try:
        rows = tuple(con.execute(f"SELECT count(*) FROM {t}").fetchone()[0]
                     for t in ("queue_items", "runs", "audit_log"))
    finally:
        con.close()
    return (*rows, sorted(str(p) for p in Path(settings.series_url).rglob("*.parquet")))


@pytest.mark.parametrize(("payload", "path"), CATALOGUE)
def test_catalogue(client, settings, payload, path):
    client.post(f"{API}/queue/pause")
    before = _counts(settings)
    r = client.post(f"{API}/queue/items", json=payload)
    if path is None:
        assert r.status_code == 201
        return
    assert r.status_code == 422, r.text
    body = r.json()
    assert body["message"]
    assert any(e["path"] == path or e["path"].startswith(path) for e in body["errors"]), body
    assert _counts(settings) == before
    r = client.post(f"{API}/queue/batch", json={"items": [{"kind": "impact"}, payload]})
    assert r.status_code == 422
    assert _counts(settings) == before  # the valid first item was not stored either


@pytest.mark.parametrize("raw", RAW)
def test_non_json_and_non_finite_bodies(client, settings, raw):
    before = _counts(settings)
    r = client.post(f"{API}/queue/items", content=raw, headers={"content-type":
                                                                "application/json"})
    assert r.status_code == 422, (raw[:40], r.status_code, r.text[:200])
    assert r.json()["message"]
    assert _counts(settings) == before


def test_a_huge_batch_is_refused_whole(client, settings):
    before = _counts(settings)
    items = [{"kind": "impact"}] * 1001
    r = client.post(f"{API}/queue/batch", content=json.dumps({"items": items}),
                    headers={"content-type": "application/json"})
    assert r.status_code == 422 and "at most 1000" in r.json()["message"]
    assert _counts(settings) == before
