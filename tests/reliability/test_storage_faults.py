"""A full disk or a locked database during a run: a clear error, the run failed, nothing corrupt."""

import sqlite3
import threading
import time

from fastapi.testclient import TestClient

from tests.vsl_lab.conftest import ADMIN, auth, wait_item
from vsl_lab.api.app import create_app
from vsl_lab.db.engine import backup
from vsl_lab.settings import Settings

API = "/api/v1"


def _integrity(path) -> str:
    con = sqlite3.connect(path)
    try:
        return con.execute("PRAGMA integrity_check").fetchone()[0]
    finally:
        con.close()


def test_disk_full_during_a_run(tmp_path):
    path = tmp_path / "full.sqlite3"
    # room for the schema and a little more: a long motion run cannot fit
    settings = Settings(database_url=f"sqlite:///{path}", viewer_enabled=False,
                        bootstrap_token=ADMIN, sqlite_max_pages=60)
    with TestClient(create_app(settings)) as c:
        c.headers.update(auth(ADMIN))
        item = c.post(f"{API}/queue/items", json={"kind": "motion", "settle_s": 30.0}).json()
        ended = wait_item(c, item["id"])
        assert ended["state"] == "failed"
        assert "full" in ended["error"]
        run = c.get(f"{API}/runs/{ended['run_id']}").json()
        assert run["status"] == "failed"
        # the server still answers and refuses nothing it should accept
        assert c.get(f"{API}/runs").status_code == 200
    assert _integrity(path) == "ok"


def test_database_locked_during_a_run(tmp_path):
    path = tmp_path / "locked.sqlite3"
    settings = Settings(database_url=f"sqlite:///{path}", viewer_enabled=False,
                        bootstrap_token=ADMIN, busy_timeout_ms=300)
    with TestClient(create_app(settings)) as c:
        c.headers.update(auth(ADMIN))
        item = c.post(f"{API}/queue/items", json={"kind": "motion", "realtime": True}).json()
        wait_item(c, item["id"], states=("running",))
        locker = sqlite3.connect(path, timeout=5, check_same_thread=False)
        locker.execute("BEGIN EXCLUSIVE")
        release = threading.Timer(2.0, locker.rollback)
        release.start()
        ended = wait_item(c, item["id"], timeout_s=60)
        release.join()
        locker.close()
        assert ended["state"] == "failed"
        assert "locked" in ended["error"]
        time.sleep(0.2)
        again = c.post(f"{API}/queue/items", json={"kind": "impact"}).json()
        assert wait_item(c, again["id"])["state"] == "completed"  # it recovers
    assert _integrity(path) == "ok"


def test_online_backup_and_restore(tmp_path):
    path = tmp_path / "live.sqlite3"
    settings = Settings(database_url=f"sqlite:///{path}", viewer_enabled=False,
                        bootstrap_token=ADMIN)
    with TestClient(create_app(settings)) as c:
        c.headers.update(auth(ADMIN))
        ids = [c.post(f"{API}/queue/items", json={"kind": "impact", "seed": s}).json()["id"]
               for s in range(3)]
        runs = [wait_item(c, i)["run_id"] for i in ids]
        before = [c.get(f"{API}/runs/{r}").json() for r in runs]
        series = c.get(f"{API}/runs/{runs[0]}/series", params={"format": "npz"}).content
        copy = tmp_path / "backup" / "copy.sqlite3"
        pages = backup(settings.database_url, str(copy))  # while the server runs
        assert pages > 0
    restored = Settings(database_url=f"sqlite:///{copy}", viewer_enabled=False,
                        bootstrap_token=ADMIN)
    with TestClient(create_app(restored)) as c:
        c.headers.update(auth(ADMIN))
        assert [c.get(f"{API}/runs/{r}").json() for r in runs] == before
        assert c.get(f"{API}/runs/{runs[0]}/series", params={"format": "npz"}).content == series
