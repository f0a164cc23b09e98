"""Text a user sends (a run's note, a token's name) never holds NUL, which PostgreSQL's text
cannot store: a 422 naming the field on both databases, not a database error."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient

pytestmark = pytest.mark.both_databases


def test_token_name_with_nul_is_a_422(client: TestClient) -> None:
    r = client.post("/api/v1/tokens", json={"name": "al\x00ice", "role": "viewer"})
    assert r.status_code == 422, r.text
    assert r.json()["errors"][0]["path"] == "name"


def test_run_note_with_nul_is_a_422(client: TestClient) -> None:
    item = client.post("/api/v1/queue/items", json={"kind": "impact", "store_series": False})
    assert item.status_code == 201, item.text
    from tests.vsl_lab.conftest import wait_item

    run_id = wait_item(client, item.json()["id"])["run_id"]
    r = client.patch(f"/api/v1/runs/{run_id}", json={"note": "bad\x00note"})
    assert r.status_code == 422, r.text
    assert r.json()["errors"][0]["path"] == "note"
    r = client.patch(f"/api/v1/runs/{run_id}", json={"note": "fine ψ note"})
    assert r.status_code == 200 and r.json()["note"] == "fine ψ note"
