"""Runs through the API keep their samples in the Parquet store, not in SQL: one sealed file
per run, bit-exact against the core, metrics-only items, the README's one-liners, backup."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import sqlalchemy as sa

from tests.vsl_lab.conftest import ADMIN, auth, wait_item
from vsl import simulate_impact, simulate_motion
from vsl.impact import IMPACT_CHANNELS, ImpactExperiment
from vsl.sim import CHANNELS, MotionExperiment
from vsl_lab.services.artifacts import SeriesStore

API = "/api/v1"


def _run(client, spec: dict) -> dict:
    item = client.post(f"{API}/queue/items", json=spec).json()
    done = wait_item(client, item["id"])
    assert done["state"] == "completed", done
    return client.get(f"{API}/runs/{done['run_id']}").json()


@pytest.mark.both_databases
def test_samples_go_to_one_parquet_file_per_run_not_to_sql(client, settings):
    motion = _run(client, {"kind": "motion", "seed": 4})
    impact = _run(client, {"kind": "impact", "seed": 5})
    store = SeriesStore(settings.series_url)
    for run, ref, names in (
            (motion, simulate_motion(MotionExperiment(seed=4)).data, CHANNELS),
            (impact, simulate_impact(ImpactExperiment(seed=5)).data, IMPACT_CHANNELS)):
        files = store.files(run["kind"], run["id"])
        assert files.sealed is not None and files.parts == []
        assert run["n_samples"] == ref.shape[0]
        got = store.read_all(run["kind"], run["id"], run["n_samples"], list(names))
        np.testing.assert_array_equal(got.view(np.uint32),
                                      ref.astype(np.float32).view(np.uint32))
    engine = sa.create_engine(settings.database_url)
    try:
        assert "run_chunks" not in sa.inspect(engine).get_table_names()
    finally:
        engine.dispose()


@pytest.mark.both_databases
def test_a_metrics_only_item_keeps_its_metrics_and_no_samples(client, settings):
    run = _run(client, {"kind": "impact", "seed": 6, "store_series": False})
    ref = simulate_impact(ImpactExperiment(seed=6))
    assert run["hic15"] == pytest.approx(ref.metrics.hic15, rel=1e-12)
    assert run["n_samples"] == 0
    assert list(run["channels"]) == list(IMPACT_CHANNELS)
    assert not Path(SeriesStore(settings.series_url).run_dir("impact", run["id"])).exists()
    series = client.get(f"{API}/runs/{run['id']}/series").json()
    assert series["t_s"] == [] and series["channels"]["contact_force_n"] == []


@pytest.mark.both_databases
def test_the_readme_one_liners_open_every_run(client, settings):
    """The README's pandas and DuckDB lines, on this database's store."""
    duckdb = pytest.importorskip("duckdb")
    pd = pytest.importorskip("pandas")
    runs = [_run(client, {"kind": "motion", "seed": 1}), _run(client, {"kind": "impact"}),
            _run(client, {"kind": "motion", "seed": 2})]
    root = settings.series_url
    every = duckdb.sql(f"SELECT * FROM read_parquet('{root}/*/*/*.parquet', "
                       "hive_partitioning = true, union_by_name = true)").df()
    counts = every.groupby(["kind", "run_id"]).size().to_dict()
    assert counts == {(r["kind"], r["id"]): r["n_samples"] for r in runs}
    motion = pd.read_parquet(f"{root}/kind=motion")
    first = motion[motion.run_id == runs[0]["id"]].sort_values("sample_index")
    want = client.get(f"{API}/runs/{runs[0]['id']}/series", params={"format": "json"}).json()
    np.testing.assert_array_equal(first["q1_rad"].to_numpy(),
                                  np.asarray(want["channels"]["q1_rad"], dtype=np.float32))


def test_backup_covers_database_and_series_and_the_copy_serves_them(client, settings,
                                                                     tmp_path, monkeypatch):
    from fastapi.testclient import TestClient

    from vsl_lab.api.app import create_app
    from vsl_lab.cli import main

    run = _run(client, {"kind": "motion", "seed": 8})
    before = client.get(f"{API}/runs/{run['id']}/series", params={"format": "npz"}).content
    monkeypatch.setenv("VSL_LAB_DATABASE_URL", settings.database_url)
    target = tmp_path / "backups" / "copy.sqlite3"
    assert main(["db", "backup", str(target)]) == 0
    assert (tmp_path / "backups" / "copy.series").is_dir()
    restored = settings.model_copy(update={"database_url": f"sqlite:///{target}"})
    with TestClient(create_app(restored)) as c:
        c.headers.update(auth(ADMIN))
        after = c.get(f"{API}/runs/{run['id']}/series", params={"format": "npz"}).content
    assert after == before


def test_restore_puts_back_the_series_of_the_backup(settings, tmp_path, monkeypatch):
    from fastapi.testclient import TestClient

    from vsl_lab.api.app import create_app
    from vsl_lab.cli import main

    monkeypatch.setenv("VSL_LAB_DATABASE_URL", settings.database_url)
    backup = tmp_path / "backups" / "b.sqlite3"
    with TestClient(create_app(settings)) as c:
        c.headers.update(auth(ADMIN))
        kept = _run(c, {"kind": "impact", "seed": 9})
        before = c.get(f"{API}/runs/{kept['id']}/series", params={"format": "npz"}).content
        assert main(["db", "backup", str(backup)]) == 0
        later = _run(c, {"kind": "motion", "seed": 10})  # after the backup: not in it
    assert main(["db", "restore", str(backup), "--yes"]) == 0  # with the server stopped
    store = SeriesStore(settings.series_url)
    assert sorted(store.runs()) == [("impact", kept["id"])]
    assert store.files("motion", later["id"]).sealed is None
    with TestClient(create_app(settings)) as c:
        c.headers.update(auth(ADMIN))
        after = c.get(f"{API}/runs/{kept['id']}/series", params={"format": "npz"}).content
    assert after == before
