"""A full disk or a locked database during a run: a clear error, the run failed, nothing corrupt."""

import sqlite3
import subprocess
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from fastapi.testclient import TestClient

from tests.vsl_lab.conftest import ADMIN, auth, wait_item
from vsl.sim import MotionExperiment, simulate_motion
from vsl_lab.api.app import create_app
from vsl_lab.db.engine import backup
from vsl_lab.services.artifacts import backup_beside
from vsl_lab.settings import Settings

API = "/api/v1"


def _integrity(path) -> str:
    con = sqlite3.connect(path)
    try:
        return con.execute("PRAGMA integrity_check").fetchone()[0]
    finally:
        con.close()


def test_a_long_run_fits_a_database_near_its_page_cap(tmp_path):
    """Samples are not in SQL: a database with room for little more than its schema (which a
    long motion run filled when its samples were rows) records the run whole."""
    path = tmp_path / "full.sqlite3"
    settings = Settings(database_url=f"sqlite:///{path}", viewer_enabled=False,
                        bootstrap_token=ADMIN, sqlite_max_pages=60)
    with TestClient(create_app(settings)) as c:
        c.headers.update(auth(ADMIN))
        item = c.post(f"{API}/queue/items", json={"kind": "motion", "settle_s": 30.0}).json()
        ended = wait_item(c, item["id"])
        assert ended["state"] == "completed", ended
        run = c.get(f"{API}/runs/{ended['run_id']}").json()
        ref = simulate_motion(MotionExperiment(settle_s=30.0))
        assert run["n_samples"] == ref.data.shape[0]
    assert _integrity(path) == "ok"


@pytest.fixture
def small_disk(tmp_path: Path) -> Iterator[Path]:
    """A real 256 KiB file system (tmpfs) for the run series; skipped where mounting is not
    allowed."""
    mount = tmp_path / "small"
    mount.mkdir()
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=256k", "tmpfs", str(mount)],
                          capture_output=True, text=True)
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {done.stderr.strip()}")
    try:
        yield mount
    finally:
        subprocess.run(["umount", "-l", str(mount)], check=False)


def test_series_disk_full_during_a_run(tmp_path, small_disk):
    """The artifact store's disk fills during a long motion run: the run ends failed with the
    reason, what was stored reads back as the run's first samples, the server goes on."""
    settings = Settings(database_url=f"sqlite:///{tmp_path / 'lab.sqlite3'}",
                        artifacts_url=str(small_disk / "series"), viewer_enabled=False,
                        bootstrap_token=ADMIN)
    with TestClient(create_app(settings)) as c:
        c.headers.update(auth(ADMIN))
        spec = {"kind": "motion", "settle_s": 60.0, "seed": 5}
        ended = wait_item(c, c.post(f"{API}/queue/items", json=spec).json()["id"])
        assert ended["state"] == "failed"
        assert "No space left on device" in ended["error"]
        run = c.get(f"{API}/runs/{ended['run_id']}").json()
        assert run["status"] == "failed" and run["n_samples"] > 0
        got = c.get(f"{API}/runs/{run['id']}/series", params={"channels": "q1_rad"}).json()
        ref = simulate_motion(MotionExperiment(settle_s=60.0, seed=5))
        assert len(got["t_s"]) == run["n_samples"] < ref.data.shape[0]
        np.testing.assert_array_equal(np.asarray(got["channels"]["q1_rad"], np.float32),
                                      ref.q1_rad[:run["n_samples"]].astype(np.float32))
        assert c.get(f"{API}/runs").status_code == 200
    assert _integrity(tmp_path / "lab.sqlite3") == "ok"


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
        backup_beside(settings.series_url, str(copy))  # and the series (as the CLI does)
    restored = Settings(database_url=f"sqlite:///{copy}", viewer_enabled=False,
                        bootstrap_token=ADMIN)
    with TestClient(create_app(restored)) as c:
        c.headers.update(auth(ADMIN))
        assert [c.get(f"{API}/runs/{r}").json() for r in runs] == before
        assert c.get(f"{API}/runs/{runs[0]}/series", params={"format": "npz"}).content == series
