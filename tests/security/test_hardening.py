"""Sign-in rate limit, CORS, request size, path traversal, nested JSON, secrets out of logs."""

import json

import pytest
from fastapi.testclient import TestClient

from tests.vsl_lab.conftest import ADMIN, auth, wait_item
from vsl_lab.api.app import create_app
from vsl_lab.settings import Settings

API = "/api/v1"


def test_failed_sign_ins_are_rate_limited(tmp_path):
    settings = Settings(database_url=f"sqlite:///{tmp_path / 'r.sqlite3'}", viewer_enabled=False,
                        bootstrap_token=ADMIN, signin_failures_per_minute=5)
    with TestClient(create_app(settings)) as c:
        codes = [c.get(f"{API}/queue/items", headers=auth(f"vsl_wrong_{i:08d}")).status_code
                 for i in range(8)]
        assert codes[:5] == [401] * 5 and codes[5:] == [429] * 3
        r = c.get(f"{API}/queue/items", headers=auth("vsl_wrong_again_0000"))
        assert r.status_code == 429 and "try again" in r.json()["message"]
        # a valid token is never refused: guessing cannot lock an operator out
        assert c.get(f"{API}/queue/items", headers=auth(ADMIN)).status_code == 200


def test_cors_is_closed_by_default(client):
    r = client.options(f"{API}/queue/items", headers={
        "Origin": "http://evil.example", "Access-Control-Request-Method": "POST"})
    assert "access-control-allow-origin" not in {k.lower() for k in r.headers}
    r = client.get(f"{API}/health", headers={"Origin": "http://evil.example"})
    assert "access-control-allow-origin" not in {k.lower() for k in r.headers}


def test_oversized_bodies_are_refused(client):
    big = {"items": [{"kind": "motion"}] * 80_000}
    r = client.post(f"{API}/queue/batch", content=json.dumps(big),
                    headers={"content-type": "application/json"})
    assert r.status_code == 413
    assert client.get(f"{API}/queue/items").json()["count"] == 0


def test_deeply_nested_json_is_a_422_not_a_crash(client):
    nested = "[" * 5000 + "]" * 5000
    r = client.post(f"{API}/queue/items", content=nested,
                    headers={"content-type": "application/json"})
    assert r.status_code == 422
    deep = {"kind": "motion", "gains": {"kp": {"a": {"b": {"c": 1}}}}}
    assert client.post(f"{API}/queue/items", json=deep).status_code == 422


@pytest.mark.parametrize("path", ["/../../etc/passwd", "/%2e%2e/%2e%2e/etc/passwd",
                                  "/..%2f..%2fetc%2fpasswd", "/vendor/uplot/../../../app.js",
                                  "/static/../../backend/vsl_lab/settings.py"])
def test_no_path_traversal_in_static_files(client, path):
    r = client.get(path)
    assert r.status_code in (404, 400) or b"root:" not in r.content
    assert b"BaseSettings" not in r.content and b"root:x:" not in r.content


def test_no_token_ever_reaches_the_logs(tmp_path, caplog):
    import logging

    caplog.set_level(logging.DEBUG)
    settings = Settings(database_url=f"sqlite:///{tmp_path / 'l.sqlite3'}", viewer_enabled=False,
                        bootstrap_token=ADMIN)
    with TestClient(create_app(settings)) as c:
        c.headers.update(auth(ADMIN))
        secret = c.post(f"{API}/tokens", json={"name": "x", "role": "operator"}).json()["token"]
        c.get(f"{API}/queue/items", headers=auth("vsl_wrong_token_000000"))
        item = c.post(f"{API}/queue/items", json={"kind": "impact"}, headers=auth(secret)).json()
        wait_item(c, item["id"])
    text = caplog.text
    assert ADMIN not in text and secret not in text and "vsl_wrong_token" not in text


def test_the_interlocks_hold_under_random_request_sequences(client):
    """A seeded storm of submissions, batches, moves and patches: nothing stored or run ever
    exceeds the HIC-derived velocity limit or leaves the rig's stiffness range."""
    import random

    rng = random.Random(2026)
    limit = client.get(f"{API}/rig").json()["velocity_limit_rad_s"]
    client.post(f"{API}/queue/pause")
    for _ in range(150):
        valid = rng.random() < 0.3
        spec = {"kind": "motion",
                "v_max_rad_s": rng.choice([0.5, limit] if valid else
                                          [limit * 1.0001, 2.0, 1e9, -1.0, "1e3", 0.5]),
                "k_min_n_per_m": 140.0 if valid else rng.choice([140.0, 139.0, 1.0, 5000.0]),
                "k_max_n_per_m": 3900.0 if valid else rng.choice([3900.0, 3901.0, 1e6]),
                "stiffness_mode": rng.choice(["scheduled", "constant"]),
                "k_constant_n_per_m": 3900.0 if valid else rng.choice([3900.0, 10.0, 1e5])}
        op = rng.random()
        if op < 0.6:
            client.post(f"{API}/queue/items", json=spec)
        elif op < 0.8:
            client.post(f"{API}/queue/batch", json={"items": [spec, {"kind": "impact"}]})
        elif op < 0.9:
            client.post(f"{API}/queue/items/{rng.randint(1, 50)}/move",
                        json={"position": rng.randint(1, 5)})
        else:
            client.patch(f"{API}/runs/{rng.randint(1, 5)}", json={"v_max_rad_s": 100})
    items = client.get(f"{API}/queue/items").json()["items"]
    for it in items:
        s = it["spec"]
        if s["kind"] == "motion":
            assert s["v_max_rad_s"] <= limit
            for k in ("k_min_n_per_m", "k_max_n_per_m", "k_constant_n_per_m"):
                assert 140.0 <= s[k] <= 3900.0
    assert any(it["kind"] == "motion" for it in items)  # some valid ones got through


def test_a_lower_hic_limit_after_restart_stops_queued_items_at_start(tmp_path):
    path = tmp_path / "i.sqlite3"
    first = Settings(database_url=f"sqlite:///{path}", viewer_enabled=False,
                     bootstrap_token=ADMIN)
    with TestClient(create_app(first)) as c:
        c.headers.update(auth(ADMIN))
        c.post(f"{API}/queue/pause")
        item = c.post(f"{API}/queue/items", json={"kind": "motion"}).json()
    stricter = Settings(database_url=f"sqlite:///{path}", viewer_enabled=False,
                        bootstrap_token=ADMIN, hic_max=0.001)
    with TestClient(create_app(stricter)) as c:
        c.headers.update(auth(ADMIN))
        c.post(f"{API}/queue/resume")
        ended = wait_item(c, item["id"])
        assert ended["state"] == "failed"
        assert "safety interlock" in ended["error"] and "HIC-derived limit" in ended["error"]
        run = c.get(f"{API}/runs/{ended['run_id']}").json()
        assert run["n_samples"] == 0  # the rig never moved
