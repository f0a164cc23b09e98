"""Both server databases: time stamps are instants whatever the database's time zone, and
``vsl-lab db backup`` / ``db restore`` bring back every run and its series (SQLite and
PostgreSQL, whose throwaway server runs with TimeZone Asia/Kathmandu, UTC+05:45)."""

from __future__ import annotations

import os
import subprocess
import sys
from datetime import UTC, datetime, timedelta
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import text

from tests.vsl_lab.conftest import ADMIN, ROOT, auth, wait_item
from tests.vsl_lab.pg import SERVER_TIMEZONE, PostgresServer
from tests.waiting import wait_for
from vsl_lab.api.app import create_app
from vsl_lab.settings import Settings

API = "/api/v1"
pytestmark = pytest.mark.both_databases


def test_time_stamps_are_instants_whatever_the_databases_time_zone(client: TestClient,
                                                                   settings: Settings) -> None:
    before = datetime.now(UTC)
    item = client.post(f"{API}/queue/items", json={"kind": "impact"}).json()
    run = client.get(f"{API}/runs/{wait_item(client, item['id'])['run_id']}").json()
    after = datetime.now(UTC)
    for t in ("created_at", "started_at", "finished_at"):
        stamp = datetime.fromisoformat(run[t])
        assert stamp.utcoffset() == timedelta(0)
        assert before - timedelta(seconds=1) <= stamp <= after + timedelta(seconds=1), (t, stamp)
    # the filter language compares instants too
    hour_ago = (before - timedelta(hours=1)).isoformat()
    in_an_hour = (after + timedelta(hours=1)).isoformat()
    assert client.get(f"{API}/runs", params={
        "filter": f"created_at > '{hour_ago}' and created_at < '{in_an_hour}'"}
                      ).json()["count"] == 1
    lab = client.app.state.lab  # type: ignore[attr-defined]
    with lab.engine.connect() as conn:
        if conn.dialect.name == "postgresql":
            assert conn.execute(text("SHOW TimeZone")).scalar() == SERVER_TIMEZONE
            kind = conn.execute(text(
                "SELECT data_type FROM information_schema.columns "
                "WHERE table_name = 'runs' AND column_name = 'created_at'")).scalar()
            assert kind == "timestamp with time zone"
            # read in UTC by the database itself: the same instant
            raw = conn.execute(text("SELECT created_at AT TIME ZONE 'UTC' FROM runs")).scalar()
            assert abs(raw.replace(tzinfo=UTC) - datetime.fromisoformat(run["created_at"])
                       ) < timedelta(seconds=1)


def _cli(env: dict[str, str], *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "vsl_lab.cli", *args], env=env, cwd=ROOT,
                          capture_output=True, text=True, timeout=600, check=False)


def _fresh(database_kind: str, tmp_path: Path, request: pytest.FixtureRequest) -> str:
    if database_kind == "sqlite":
        return f"sqlite:///{tmp_path / 'restored' / 'lab.sqlite3'}"
    pg: PostgresServer = request.getfixturevalue("postgres")
    return pg.url(pg.create_database())


def test_backup_and_restore_bring_back_every_run_and_its_series(
        settings: Settings, database_kind: str, tmp_path: Path,
        request: pytest.FixtureRequest) -> None:
    with TestClient(create_app(settings)) as c:
        c.headers.update(auth(ADMIN))
        ids = [c.post(f"{API}/queue/items", json={"kind": "impact", "seed": s}).json()["id"]
               for s in range(2)]
        motion = c.post(f"{API}/queue/items", json={"kind": "motion", "seed": 1}).json()["id"]
        runs = [wait_item(c, i)["run_id"] for i in [*ids, motion]]
        before = [c.get(f"{API}/runs/{r}").json() for r in runs]
        series = c.get(f"{API}/runs/{runs[-1]}/series", params={"format": "npz"}).content
        env = {**os.environ, "VSL_LAB_DATABASE_URL": settings.database_url}
        if settings.artifacts_url:
            env["VSL_LAB_ARTIFACTS_URL"] = settings.artifacts_url
        dump = tmp_path / "backups" / "lab.backup"
        done = _cli(env, "db", "backup", str(dump))  # while the server runs
        assert done.returncode == 0, done.stderr
        assert dump.exists() and dump.stat().st_size > 0
        assert _cli(env, "db", "backup", str(dump)).returncode != 0  # never overwrites
    target = _fresh(database_kind, tmp_path, request)
    store = None if target.startswith("sqlite") else str(tmp_path / "restored-series")
    env = {**os.environ, "VSL_LAB_DATABASE_URL": target}
    if store:
        env["VSL_LAB_ARTIFACTS_URL"] = store
    refused = _cli(env, "db", "restore", str(dump))
    assert refused.returncode != 0 and "--yes" in refused.stderr + refused.stdout
    done = _cli(env, "db", "restore", str(dump), "--yes")
    assert done.returncode == 0, done.stderr
    restored = Settings(database_url=target, viewer_enabled=False, bootstrap_token=ADMIN,
                        artifacts_url=store)
    with TestClient(create_app(restored)) as c:
        c.headers.update(auth(ADMIN))  # the tokens came back too
        assert [c.get(f"{API}/runs/{r}").json() for r in runs] == before
        assert c.get(f"{API}/runs/{runs[-1]}/series", params={"format": "npz"}
                     ).content == series
        again = c.post(f"{API}/queue/items", json={"kind": "impact"}).json()
        assert again["id"] > max(ids)  # the sequences came back with the rows
        assert wait_item(c, again["id"])["state"] == "completed"


def test_a_large_batch_is_accepted_and_audited_on_both(client: TestClient) -> None:
    """PostgreSQL enforces VARCHAR lengths (SQLite does not): a batch of 150 once hit the audit
    target's 64 characters there and answered 500."""
    client.post(f"{API}/queue/pause")
    r = client.post(f"{API}/queue/batch", json={"items": [{"kind": "impact", "seed": s}
                                                          for s in range(150)]})
    assert r.status_code == 202, r.text  # over batch_check_inline_max: a pending batch
    batch_id = r.json()["id"]
    body = wait_for(lambda: (got := client.get(f"{API}/queue/batches/{batch_id}").json())
                    ["state"] != "checking" and got, 300, f"the end of batch {batch_id}'s checks")
    assert body["state"] == "queued", body
    ids = body["item_ids"]
    submit = next(e for e in client.get(f"{API}/audit").json()["items"]
                  if e["action"] == "submit")
    assert submit["target"] == f"{ids[0]}-{ids[-1]}" and submit["detail"]["count"] == 150
