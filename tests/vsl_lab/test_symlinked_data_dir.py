"""A data directory reached through a symbolic link (issue 19, "not yet tried"): runs store,
seal, read back exactly and survive the orphan sweep; nothing is written beside the link."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from fastapi.testclient import TestClient

from tests.vsl_lab.conftest import ADMIN, auth, wait_item
from vsl.sim import MotionExperiment, simulate_motion
from vsl_lab.api.app import create_app
from vsl_lab.db.migrate import upgrade
from vsl_lab.services.artifacts import SeriesStore
from vsl_lab.services.series_sweep import sweep
from vsl_lab.settings import Settings

API = "/api/v1"


@pytest.mark.safety
def test_a_symlinked_data_directory_keeps_every_run(tmp_path: Path) -> None:
    real = tmp_path / "disk"
    real.mkdir()
    link = tmp_path / "data"
    link.symlink_to(real, target_is_directory=True)
    url = f"sqlite:///{link}/lab.sqlite3"
    upgrade(url)
    settings = Settings(database_url=url, viewer_enabled=False, bootstrap_token=ADMIN,
                        chunk_seconds=0.25)
    spec = {"kind": "motion", "target_angle_rad": 0.5, "settle_s": 0.1}
    with TestClient(create_app(settings)) as c:
        c.headers.update(auth(ADMIN))
        item = c.post(f"{API}/queue/items", json=spec).json()
        ended = wait_item(c, item["id"])
        assert ended["state"] == "completed", ended
        run = c.get(f"{API}/runs/{ended['run_id']}").json()
        series = c.get(f"{API}/runs/{run['id']}/series", params={"max_points": 10**6}).json()
    # the samples are the core's own simulation of the spec, exactly (float32)
    truth = simulate_motion(MotionExperiment(target_angle_rad=0.5, settle_s=0.1))
    assert run["n_samples"] == truth.data.shape[0]
    q1 = np.asarray(series["channels"]["q1_rad"], dtype=np.float32)
    np.testing.assert_array_equal(q1, truth.q1_rad)
    # everything lives on the link's target; nothing was created beside the link
    assert sorted(p.name for p in tmp_path.iterdir()) == ["data", "disk"]
    sealed = [p for p in real.rglob("*.parquet")]
    assert sealed, list(real.rglob("*"))
    assert not [p for p in real.rglob("*.tmp")]
    # the orphan sweep sees the run as the database's and removes nothing
    from sqlalchemy import create_engine
    from sqlalchemy.orm import sessionmaker

    factory = sessionmaker(create_engine(url))
    report = sweep(SeriesStore(str(link / "series")) if (link / "series").exists()
                   else SeriesStore(settings.series_url), factory, min_age_s=0.0)
    assert report.files == 0
    assert all(p.exists() for p in sealed)
    assert os.path.islink(link)
