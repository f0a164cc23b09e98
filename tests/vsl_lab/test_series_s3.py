"""The series store on S3, over real HTTP: moto's S3 server (an emulation of the S3 API, not
AWS itself) on 127.0.0.1 with s3fs, behind real ``vsl-lab serve``, ``api`` and ``worker``
processes with ``VSL_LAB_ARTIFACTS_URL=s3://bucket/prefix`` and the endpoint in the standard
``AWS_ENDPOINT_URL_S3`` (botocore reads it; the store takes no endpoint setting of its own).

A motion run's samples go to one sealed object in the bucket and read back over the API bit
for bit against the core (ranges, decimation, a run read while it is recorded by another
process, a run cut short by SIGKILL); pandas and DuckDB open the objects directly; a local Dask
cluster's workers put their runs' objects themselves; a write that fails leaves no object;
``vsl-lab db backup`` copies the objects beside the database copy and ``db restore`` puts them
back; the orphan sweep removes what it promises (by the objects' LastModified) and nothing
else; migration 0003 moves old blobs into the bucket and back.
"""

from __future__ import annotations

import io
import os
import subprocess
import sys
import time
import uuid
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import duckdb
import numpy as np
import pandas as pd
import pytest
import s3fs
from moto.server import ThreadedMotoServer

from tests.vsl_lab.conftest import ROOT, ServerProcess, free_port, wait_item
from vsl import simulate_motion
from vsl.sim import CHANNELS, MotionExperiment
from vsl_lab.db.engine import make_engine, make_sessionmaker
from vsl_lab.services import series_sweep
from vsl_lab.services.artifacts import SeriesStore

API = "/api/v1"
FS_HZ = 2000.0


@dataclass(frozen=True)
class S3:
    endpoint: str
    env: dict[str, str]

    def fs(self) -> s3fs.S3FileSystem:
        """A client of our own (not the store's), that lists what is really there."""
        return s3fs.S3FileSystem(endpoint_url=self.endpoint, key="testing", secret="testing",
                                 skip_instance_cache=True, use_listings_cache=False)

    def bucket(self) -> str:
        name = f"lab-{uuid.uuid4().hex[:12]}"
        self.fs().mkdir(name)
        return name


@pytest.fixture(scope="module")
def s3(tmp_path_factory: pytest.TempPathFactory) -> Iterator[S3]:
    port = free_port()
    server = ThreadedMotoServer(ip_address="127.0.0.1", port=port, verbose=False)
    server.start()
    endpoint = f"http://127.0.0.1:{port}"
    nothing = str(tmp_path_factory.mktemp("aws") / "none")  # no profile of this machine's
    env = {"AWS_ENDPOINT_URL_S3": endpoint, "AWS_ACCESS_KEY_ID": "testing",
           "AWS_SECRET_ACCESS_KEY": "testing", "AWS_DEFAULT_REGION": "us-east-1",
           "AWS_CONFIG_FILE": nothing, "AWS_SHARED_CREDENTIALS_FILE": nothing}
    try:
        yield S3(endpoint, env)
    finally:
        server.stop()


@pytest.fixture
def in_process(s3: S3, monkeypatch: pytest.MonkeyPatch) -> None:
    """This process's own SeriesStore objects reach the emulated S3 too."""
    for key, value in s3.env.items():
        monkeypatch.setenv(key, value)
    s3fs.S3FileSystem.clear_instance_cache()


def _server(s3: S3, tmp_path: Path, url: str, command: str = "serve",
            args: tuple[str, ...] = (), name: str = "server",
            database_url: str | None = None) -> ServerProcess:
    srv = ServerProcess(database_url or tmp_path / "lab.sqlite3", tmp_path / f"{name}.log",
                        command, args)
    srv.env.update(s3.env, VSL_LAB_ARTIFACTS_URL=url)
    return srv


def _motion(client, seed: int, **extra) -> dict:  # type: ignore[no-untyped-def]
    item = client.post(f"{API}/queue/items", json={"kind": "motion", "seed": seed, **extra})
    assert item.status_code == 201, item.text
    done = wait_item(client, item.json()["id"], timeout_s=120)
    assert done["state"] == "completed", done
    return client.get(f"{API}/runs/{done['run_id']}").json()


def _npz(client, run_id: int, **params) -> dict[str, np.ndarray]:  # type: ignore[no-untyped-def]
    r = client.get(f"{API}/runs/{run_id}/series", params={"format": "npz", **params})
    assert r.status_code == 200, r.text
    with np.load(io.BytesIO(r.content)) as z:
        return {k: z[k] for k in z.files}


def _same(got: np.ndarray, want: np.ndarray) -> None:
    np.testing.assert_array_equal(np.asarray(got, np.float32).view(np.uint32),
                                  np.asarray(want, np.float32).view(np.uint32))


def _objects(s3: S3, prefix: str) -> dict[str, int]:
    fs = s3.fs()
    return {p[len(prefix) + 1:]: int(fs.size(p)) for p in fs.find(prefix)}


@pytest.mark.both_databases
def test_a_run_on_serve_is_one_object_in_the_bucket_and_reads_back_over_the_api(
        s3: S3, tmp_path: Path, database_url: str) -> None:
    bucket = s3.bucket()
    srv = _server(s3, tmp_path, f"s3://{bucket}/lab", database_url=database_url)
    srv.start()
    try:
        with srv.client() as c:
            run = _motion(c, seed=4)
            ref = simulate_motion(MotionExperiment(seed=4)).data.astype(np.float32)
            assert run["n_samples"] == ref.shape[0]
            whole = _npz(c, run["id"])
            for k, name in enumerate(CHANNELS):
                _same(whole[name], ref[:, k])
            part = _npz(c, run["id"], t_start=1.0, t_end=2.0, decimate=7,
                        channels="q2_rad,torque_nm")
            idx = np.rint(part["t_s"] * FS_HZ).astype(int)
            np.testing.assert_array_equal(idx, np.arange(2000, 4001, 7))
            for name in ("q2_rad", "torque_nm"):
                _same(part[name], ref[idx, CHANNELS.index(name)])
            js = c.get(f"{API}/runs/{run['id']}/series",
                       params={"t_start": 5.0, "channels": "q1_rad"}).json()
            _same(np.array(js["channels"]["q1_rad"], np.float32),
                  ref[10000:, CHANNELS.index("q1_rad")])
    finally:
        srv.stop()
    key = f"kind=motion/run_id={run['id']}/run.parquet"
    assert list(_objects(s3, f"{bucket}/lab")) == [key]  # sealed: no chunks, no temporaries
    # the README's pandas one-liner, on the bucket (with the endpoint as storage options)
    frame = pd.read_parquet(f"s3://{bucket}/lab/kind=motion", storage_options={
        "endpoint_url": s3.endpoint, "key": "testing", "secret": "testing"})
    assert set(frame.columns) == {"run_id", "sample_index", *CHANNELS}
    assert set(frame["run_id"].astype(int)) == {run["id"]}
    np.testing.assert_array_equal(frame["sample_index"], np.arange(ref.shape[0]))
    _same(frame[list(CHANNELS)].to_numpy(), ref)
    # DuckDB's one-liner through the same s3fs client (DuckDB's own httpfs extension would
    # be downloaded on first use; fsspec needs nothing more)
    con = duckdb.connect()
    con.register_filesystem(s3.fs())
    every = con.sql(f"SELECT * FROM read_parquet('s3://{bucket}/lab/*/*/*.parquet', "
                    "hive_partitioning = true, union_by_name = true)").df()
    assert every.groupby(["kind", "run_id"]).size().to_dict() == {("motion", run["id"]):
                                                                  ref.shape[0]}
    _same(every.sort_values("sample_index")[list(CHANNELS)].to_numpy(), ref)
    con.close()


def test_a_batch_on_a_local_dask_cluster_writes_its_runs_into_the_bucket(
        s3: S3, tmp_path: Path) -> None:
    """The cluster's worker processes (started by the server, with its environment) put the
    objects themselves; the server only records the runs."""
    from vsl import simulate_impact
    from vsl.impact import IMPACT_CHANNELS, ImpactExperiment

    bucket = s3.bucket()
    srv = _server(s3, tmp_path, f"s3://{bucket}/lab")
    srv.env.update(VSL_LAB_COMPUTE="local-dask", VSL_LAB_COMPUTE_WORKERS="2")
    specs = [{"kind": "impact", "seed": s, "impact_speed_m_s": 0.2 + 0.05 * s}
             for s in range(3)] + [{"kind": "motion", "seed": 2}]
    srv.start(timeout_s=120)
    try:
        with srv.client() as c:
            r = c.post(f"{API}/queue/batch", json={"items": specs})
            assert r.status_code == 201, r.text
            items = [wait_item(c, it["id"], timeout_s=180) for it in r.json()["items"]]
            got = {}
            for item in items:
                assert item["state"] == "completed", item
                run = c.get(f"{API}/runs/{item['run_id']}").json()
                got[run["id"]] = (run["kind"], _npz(c, run["id"]))
    finally:
        srv.stop()
    assert sorted(_objects(s3, f"{bucket}/lab")) == sorted(
        f"kind={kind}/run_id={run_id}/run.parquet" for run_id, (kind, _) in got.items())
    for spec, (kind, series) in zip(specs, got.values(), strict=True):
        if kind == "impact":
            ref = simulate_impact(ImpactExperiment(
                seed=spec["seed"], impact_speed_m_s=spec["impact_speed_m_s"])).data
            names = IMPACT_CHANNELS
        else:
            ref, names = simulate_motion(MotionExperiment(seed=spec["seed"])).data, CHANNELS
        for k, name in enumerate(names):
            _same(series[name], ref[:, k])


@pytest.mark.both_databases(slow_postgresql=True)
def test_an_api_process_reads_the_run_a_worker_process_records_and_seals(
        s3: S3, tmp_path: Path, database_url: str) -> None:
    """Two processes, two s3fs clients: the API's listings must not go stale while the
    worker adds chunks and then replaces them by the sealed object."""
    bucket = s3.bucket()
    url = f"s3://{bucket}/lab"
    api = _server(s3, tmp_path, url, "api", name="api", database_url=database_url)
    worker = _server(s3, tmp_path, url, "worker", ("--rig", "sim"), "worker", database_url)
    api.start()
    worker.start()
    try:
        with api.client() as c:
            item = c.post(f"{API}/queue/items",
                          json={"kind": "motion", "seed": 6, "realtime": True}).json()
            ref = simulate_motion(MotionExperiment(seed=6)).data.astype(np.float32)
            seen: list[int] = []
            deadline = time.monotonic() + 120
            while time.monotonic() < deadline:
                state = c.get(f"{API}/queue/items/{item['id']}").json()
                if state.get("run_id") is not None and c.get(
                        f"{API}/runs/{state['run_id']}").json()["channels"]:
                    got = _npz(c, state["run_id"], channels="q1_rad")
                    n = got["q1_rad"].shape[0]
                    _same(got["q1_rad"], ref[:n, 0])  # what is there is right
                    seen.append(n)
                if state["state"] not in ("queued", "running"):
                    break
                time.sleep(0.3)
            assert state["state"] == "completed", state
            assert any(0 < n < ref.shape[0] for n in seen), seen  # read while recorded
            whole = _npz(c, state["run_id"])  # after the seal removed the chunks
            for k, name in enumerate(CHANNELS):
                _same(whole[name], ref[:, k])
    finally:
        worker.stop()
        api.stop()
    assert list(_objects(s3, f"{bucket}/lab")) == [
        f"kind=motion/run_id={state['run_id']}/run.parquet"]


def test_a_hard_kill_mid_run_keeps_the_chunks_already_in_the_bucket(
        s3: S3, tmp_path: Path) -> None:
    bucket = s3.bucket()
    srv = _server(s3, tmp_path, f"s3://{bucket}/lab")
    srv.start()
    try:
        with srv.client() as c:
            item = c.post(f"{API}/queue/items",
                          json={"kind": "motion", "seed": 5, "realtime": True}).json()
            running = wait_item(c, item["id"], states=("running",))
            deadline = time.monotonic() + 60
            while (c.get(f"{API}/runs/{running['run_id']}").json()["n_samples"] == 0
                   and time.monotonic() < deadline):  # until some chunks are stored
                time.sleep(0.1)
            time.sleep(0.5)
        srv.kill()  # SIGKILL: no seal, no shutdown code
        srv.start()
        with srv.client() as c:
            done = c.get(f"{API}/queue/items/{item['id']}").json()
            assert done["state"] == "interrupted", done
            run = c.get(f"{API}/runs/{done['run_id']}").json()
            got = _npz(c, run["id"])
    finally:
        srv.stop()
    ref = simulate_motion(MotionExperiment(seed=5)).data.astype(np.float32)
    n = run["n_samples"]
    assert 0 < n < ref.shape[0]
    assert got["q1_rad"].shape == (n,)
    for k, name in enumerate(CHANNELS):
        _same(got[name], ref[:n, k])
    keys = list(_objects(s3, f"{bucket}/lab"))
    assert keys and all(k.startswith(f"kind=motion/run_id={run['id']}/") for k in keys)


def _cli(s3: S3, tmp_path: Path, url: str, *args: str) -> str:
    env = {**os.environ, **s3.env, "VSL_LAB_ARTIFACTS_URL": url,
           "VSL_LAB_DATABASE_URL": f"sqlite:///{tmp_path / 'lab.sqlite3'}"}
    done = subprocess.run([sys.executable, "-m", "vsl_lab.cli", *args], env=env, cwd=ROOT,
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stdout + done.stderr
    return done.stdout


def test_backup_copies_the_objects_and_restore_puts_them_back(s3: S3, tmp_path: Path) -> None:
    bucket = s3.bucket()
    url, prefix = f"s3://{bucket}/lab", f"{bucket}/lab"
    srv = _server(s3, tmp_path, url)
    srv.start()
    try:
        with srv.client() as c:
            kept = _motion(c, seed=8)
            before = _npz(c, kept["id"])
            backup = tmp_path / "backups" / "copy.sqlite3"
            out = _cli(s3, tmp_path, url, "db", "backup", str(backup))
            assert "backed up the run series (1 files" in out, out
            later = _motion(c, seed=9)  # after the backup: not in it
    finally:
        srv.stop()
    fs = s3.fs()
    key = f"kind=motion/run_id={kept['id']}/run.parquet"
    copied = backup.with_name("copy.series") / key
    assert copied.read_bytes() == fs.cat_file(f"{prefix}/{key}")
    assert sorted(_objects(s3, prefix)) == sorted(
        [key, f"kind=motion/run_id={later['id']}/run.parquet"])
    fs.rm_file(f"{prefix}/{key}")  # lost from the bucket
    out = _cli(s3, tmp_path, url, "db", "restore", str(backup), "--yes")
    assert f"restored 1 run series files from {copied.parents[2]}" in out, out
    assert list(_objects(s3, prefix)) == [key]
    assert fs.cat_file(f"{prefix}/{key}") == copied.read_bytes()
    srv = _server(s3, tmp_path, url, name="again")
    srv.start()
    try:
        with srv.client() as c:
            after = _npz(c, kept["id"])
    finally:
        srv.stop()
    assert sorted(after) == sorted(before)
    for name in before:
        np.testing.assert_array_equal(after[name], before[name])


def test_the_orphan_sweep_on_s3_removes_what_it_promises_and_nothing_else(
        s3: S3, tmp_path: Path, in_process: None) -> None:
    bucket = s3.bucket()
    url, prefix = f"s3://{bucket}/lab", f"{bucket}/lab"
    srv = _server(s3, tmp_path, url)
    srv.start()
    try:
        with srv.client() as c:
            run = _motion(c, seed=3)
    finally:
        srv.stop()
    fs = s3.fs()
    sealed = f"kind=motion/run_id={run['id']}/run.parquet"
    blob = fs.cat_file(f"{prefix}/{sealed}")
    planted = [f"kind=motion/run_id={run['id']}/part-000000000000.parquet",  # beside sealed
               f"kind=motion/run_id={run['id']}/.part-000000000500.parquet.ab.tmp",
               "kind=motion/run_id=999/part-000000000000.parquet",  # no such run
               f"kind=impact/run_id={run['id']}/run.parquet"]  # the id is a motion run's
    for key in planted:
        fs.pipe_file(f"{prefix}/{key}", b"PAR1 not really")
    engine = make_engine(f"sqlite:///{tmp_path / 'lab.sqlite3'}")
    factory = make_sessionmaker(engine)
    store = SeriesStore(url)
    young = series_sweep.sweep(store, factory)  # by LastModified: everything is new
    assert young.files == 0
    assert sorted(_objects(s3, prefix)) == sorted([sealed, *planted])
    report = series_sweep.sweep(store, factory, now=time.time() + 2 * series_sweep.MIN_AGE_S)
    assert report.files == len(planted), report
    assert sorted(report.runs) == sorted([("motion", run["id"]), ("motion", 999),
                                          ("impact", run["id"])])
    assert list(_objects(s3, prefix)) == [sealed]
    assert fs.cat_file(f"{prefix}/{sealed}") == blob
    engine.dispose()


def test_a_write_that_fails_half_way_leaves_no_object(s3: S3, in_process: None) -> None:
    """An S3 file object uploads what it holds when it is closed, even by an exception: the
    store must put an object only once it is written whole."""
    bucket = s3.bucket()
    store = SeriesStore(f"s3://{bucket}/lab")
    names = ["a", "b"]
    good = np.arange(20, dtype=np.float32).reshape(10, 2)
    store.write_part("motion", 1, 0, names, good)
    bad = np.zeros((store.row_group_rows + 5, 3), np.float32)  # a wrong shape, found late
    bad[:, :2] = 1.0
    with pytest.raises(ValueError, match="shape"):
        store._write_sealed("motion", 1, names, bad)
    with pytest.raises(ValueError, match="shape"):
        store.write_part("motion", 1, 10, names, bad)
    assert list(_objects(s3, f"{bucket}/lab")) == ["kind=motion/run_id=1/part-000000000000.parquet"]
    _same(store.read("motion", 1, 10, 0, 10, 1, names), good)


@pytest.mark.safety
def test_a_seal_is_read_back_and_a_short_object_keeps_the_chunks(
        s3: S3, in_process: None, monkeypatch: pytest.MonkeyPatch) -> None:
    """No fsync on S3: the sealed object's size is read back (HEAD) after its PUT, before
    the chunks go. A store that answered the PUT but kept less: the object is removed, the
    chunks stay and read exactly; a sound PUT seals as before."""
    bucket = s3.bucket()
    store = SeriesStore(f"s3://{bucket}/lab")
    names = ["a", "b"]
    data = np.arange(2 * 900, dtype=np.float32).reshape(900, 2)
    for start in (0, 300, 600):
        store.write_part("motion", 1, start, names, data[start:start + 300])
    real_pipe = store.fs.pipe_file

    def short(path: str, value: bytes, **kw: object) -> None:
        real_pipe(path, value[:-7] if path.endswith("run.parquet") else value, **kw)
    monkeypatch.setattr(store.fs, "pipe_file", short)
    with pytest.raises(OSError, match=r"kept .* bytes"):
        store.seal("motion", 1, names, 900, data)
    parts = [f"kind=motion/run_id=1/part-{i:012d}.parquet" for i in (0, 300, 600)]
    assert sorted(_objects(s3, f"{bucket}/lab")) == parts
    _same(store.read_all("motion", 1, 900, names), data)
    monkeypatch.setattr(store.fs, "pipe_file", real_pipe)
    store.seal("motion", 1, names, 900)
    assert list(_objects(s3, f"{bucket}/lab")) == ["kind=motion/run_id=1/run.parquet"]
    _same(store.read_all("motion", 1, 900, names), data)


def test_migration_0003_moves_old_blobs_into_the_bucket_and_back(
        s3: S3, tmp_path: Path, in_process: None) -> None:
    from alembic import command

    from tests.vsl_lab.test_migration_series import OLD, _old_database
    from vsl.impact import IMPACT_CHANNELS
    from vsl_lab.db.migrate import alembic_config

    bucket = s3.bucket()
    url, db = f"s3://{bucket}/lab", f"sqlite:///{tmp_path / 'old.sqlite3'}"
    want = _old_database(db)
    cfg = alembic_config(db, url)
    command.upgrade(cfg, "0003_series_to_parquet")
    assert sorted(_objects(s3, f"{bucket}/lab")) == [
        "kind=impact/run_id=2/run.parquet", "kind=motion/run_id=1/run.parquet",
        "kind=motion/run_id=3/run.parquet"]
    store = SeriesStore(url)
    for run_id, kind, names in ((1, "motion", CHANNELS), (2, "impact", IMPACT_CHANNELS),
                                (3, "motion", CHANNELS)):
        n = want[run_id].shape[0]
        _same(store.read_all(kind, run_id, n, list(names)), want[run_id])
    command.downgrade(cfg, OLD)
    assert _objects(s3, f"{bucket}/lab") == {}


def test_a_missing_bucket_fails_the_run_with_its_name_and_is_never_created(
        s3: S3, tmp_path: Path) -> None:
    missing = f"lab-missing-{uuid.uuid4().hex[:8]}"
    srv = _server(s3, tmp_path, f"s3://{missing}/lab")
    srv.start()
    try:
        with srv.client() as c:
            item = c.post(f"{API}/queue/items", json={"kind": "impact", "seed": 1}).json()
            done = wait_item(c, item["id"], timeout_s=120)
            assert done["state"] == "failed", done
            run = c.get(f"{API}/runs/{done['run_id']}").json()
            assert "bucket" in (run.get("error") or done.get("error") or "").lower(), (run, done)
            assert c.get(f"{API}/health").status_code == 200  # the server goes on
    finally:
        srv.stop()
    assert not s3.fs().exists(missing)  # a typo in the URL makes no new bucket


def test_a_backup_of_many_objects_copies_each_and_skips_one_sealed_away(
        s3: S3, tmp_path: Path, in_process: None) -> None:
    from vsl_lab.services.artifacts import _fetch, backup

    bucket = s3.bucket()
    store = SeriesStore(f"s3://{bucket}/lab")
    blobs = {run_id: f"run {run_id} ".encode() * run_id for run_id in range(1, 71)}
    s3.fs().pipe({f"{bucket}/lab/kind=impact/run_id={run_id}/run.parquet": blob
                  for run_id, blob in blobs.items()})  # more than one batch of GETs
    files, size = backup(store, str(tmp_path / "b.series"))
    assert (files, size) == (70, sum(len(b) for b in blobs.values()))
    for run_id, blob in blobs.items():
        assert (tmp_path / f"b.series/kind=impact/run_id={run_id}/run.parquet").read_bytes() \
            == blob
    gone = f"{bucket}/lab/kind=impact/run_id=7/part-000000000000.parquet"  # listed, then gone
    kept = f"{bucket}/lab/kind=impact/run_id=8/run.parquet"
    got = list(_fetch(store, [gone, kept], tmp_path / "c"))
    assert got == [tmp_path / "c/kind=impact/run_id=8/run.parquet"]
