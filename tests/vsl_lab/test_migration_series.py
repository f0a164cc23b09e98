"""Migration 0003 moves the samples of a database made with the old schema (zlib float32
blocks in ``run_chunks``) to the Parquet store, bit for bit, and its downgrade moves them back."""

from __future__ import annotations

import json
from datetime import UTC, datetime

import numpy as np
import pytest
import sqlalchemy as sa
from alembic import command
from fastapi.testclient import TestClient

from tests.vsl_lab.conftest import ADMIN, auth
from vsl import simulate_impact, simulate_motion
from vsl.impact import IMPACT_CHANNELS, ImpactExperiment
from vsl.sim import CHANNELS, MotionExperiment
from vsl_lab.api.app import create_app
from vsl_lab.db.engine import make_engine
from vsl_lab.db.migrate import alembic_config
from vsl_lab.services.artifacts import SeriesStore
from vsl_lab.services.run_sink import decode_chunk, encode_chunk
from vsl_lab.settings import Settings

OLD = "0002_worker_leases"


def _old_database(url: str) -> dict[int, np.ndarray]:
    """Runs as the old server stored them: a motion run in 500-row chunks, an impact run in
    5000-row chunks, a run with a missing chunk, and a run without samples."""
    command.upgrade(alembic_config(url), OLD)
    motion = simulate_motion(MotionExperiment(seed=11))
    impact = simulate_impact(ImpactExperiment(seed=12))
    runs = [(1, "motion", CHANNELS, motion.data, 500, {}),
            (2, "impact", IMPACT_CHANNELS, impact.data, 5000, {"t0_s": float(impact.t[0])}),
            (3, "motion", CHANNELS, motion.data[:1700], 500, {}),
            (4, "motion", CHANNELS, motion.data[:0], 500, {})]
    stored: dict[int, np.ndarray] = {}
    engine = make_engine(url)
    with engine.begin() as conn:
        for run_id, kind, names, data, rows, extra in runs:
            fs = 2000.0 if kind == "motion" else 20000.0
            conn.execute(sa.text(
                "INSERT INTO runs (id, status, kind, spec, rig_mode, software_version, "
                "created_at, channels, sample_rate_hz, n_samples, gaps, tags, metrics_extra) "
                "VALUES (:id, 'completed', :kind, :spec, 'sim', 'old', :at, :channels, :fs, "
                ":n, '[]', '[]', :extra)"),
                {"id": run_id, "kind": kind, "spec": json.dumps({"kind": kind}),
                 "at": datetime.now(UTC).replace(tzinfo=None), "channels": json.dumps(
                     list(names)), "fs": fs, "n": data.shape[0], "extra": json.dumps(extra)})
            blocks = [(seq, start, data[start:start + rows]) for seq, start in
                      enumerate(range(0, data.shape[0], rows))]
            if run_id == 3:  # the third chunk is missing: keep the first two
                blocks = [b for b in blocks if b[0] != 2]
            for seq, start, block in blocks:
                conn.execute(sa.text("INSERT INTO run_chunks VALUES (:r, :s, :i, :n, :d)"),
                             {"r": run_id, "s": seq, "i": start, "n": block.shape[0],
                              "d": encode_chunk(block)})
            stored[run_id] = data.astype(np.float32)
    engine.dispose()
    stored[3] = stored[3][:1000]
    return stored


@pytest.mark.both_databases
@pytest.mark.empty_database
def test_0003_moves_old_blobs_to_parquet_and_back(database_url, tmp_path):
    url = database_url
    series_dir = tmp_path / "moved.series"
    want = _old_database(url)
    cfg = alembic_config(url, str(series_dir))
    command.upgrade(cfg, "0003_series_to_parquet")

    engine = make_engine(url)
    with engine.connect() as conn:
        assert "run_chunks" not in sa.inspect(conn).get_table_names()
        n = dict(conn.execute(sa.text("SELECT id, n_samples FROM runs")).all())
    assert n == {k: v.shape[0] for k, v in want.items()}
    store = SeriesStore(str(series_dir))
    assert sorted(store.runs()) == [("impact", 2), ("motion", 1), ("motion", 3)]
    for run_id, kind, names in ((1, "motion", CHANNELS), (2, "impact", IMPACT_CHANNELS),
                                (3, "motion", CHANNELS)):
        got = store.read_all(kind, run_id, n[run_id], list(names))
        np.testing.assert_array_equal(got.view(np.uint32), want[run_id].view(np.uint32))

    settings = Settings(database_url=url, artifacts_url=str(series_dir), viewer_enabled=False,
                        bootstrap_token=ADMIN)
    with TestClient(create_app(settings)) as c:  # the server reads what was moved
        c.headers.update(auth(ADMIN))
        s = c.get("/api/v1/runs/2/series", params={"channels": "contact_force_n"}).json()
        np.testing.assert_array_equal(np.asarray(s["channels"]["contact_force_n"], np.float32),
                                      want[2][:, 0])
        t0 = round(float(simulate_impact(ImpactExperiment(seed=12)).t[0]) * 20000.0) / 20000.0
        assert s["t_s"][0] == t0

    command.downgrade(cfg, OLD)
    with engine.connect() as conn:
        rows = conn.execute(sa.text("SELECT run_id, start_index, n, data FROM run_chunks "
                                    "ORDER BY run_id, seq")).all()
    engine.dispose()
    back: dict[int, list[np.ndarray]] = {}
    for run_id, _start, rows_n, data in rows:
        names = CHANNELS if run_id != 2 else IMPACT_CHANNELS
        back.setdefault(run_id, []).append(decode_chunk(data, rows_n, len(names)))
    assert sorted(back) == [1, 2, 3]
    for run_id, blocks in back.items():
        np.testing.assert_array_equal(np.concatenate(blocks).view(np.uint32),
                                      want[run_id].view(np.uint32))
    assert list(store.runs()) == []

