"""Simulated items on a real local Dask cluster (127.0.0.1, no dashboard): stored as they
arrive, the same samples and metrics as the worker's own rig, paced items kept local, abort."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest
from distributed import LocalCluster
from fastapi.testclient import TestClient

from tests.vsl_lab.conftest import ADMIN, auth, wait_item
from vsl import simulate_impact, simulate_motion
from vsl.impact import IMPACT_CHANNELS, ImpactExperiment
from vsl.sim import CHANNELS, MotionExperiment
from vsl_lab.api.app import create_app
from vsl_lab.services.artifacts import SeriesStore
from vsl_lab.settings import Settings

API = "/api/v1"


@pytest.fixture(scope="module")
def cluster() -> Iterator[LocalCluster]:
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None) as c:
        yield c


def _app(settings: Settings) -> TestClient:
    c = TestClient(create_app(settings))
    c.headers.update(auth(ADMIN))
    return c


def _batch(c: TestClient, specs: list[dict]) -> list[dict]:
    r = c.post(f"{API}/queue/batch", json={"items": specs})
    assert r.status_code == 201, r.text
    return [wait_item(c, it["id"], timeout_s=120) for it in r.json()["items"]]


@pytest.mark.parametrize("n_impacts", [
    2,  # two impacts and two motions, more items than the two workers: `make test`
    pytest.param(6, marks=pytest.mark.slow),  # six impacts and two motions: `make test-slow`
])
@pytest.mark.parametrize("where", ["local-dask", "dask://"])
def test_a_batch_runs_on_the_cluster_with_the_same_results(settings, cluster, where,
                                                           n_impacts):
    """local-dask: the tasks write the Parquet files; dask://: the samples come back and the
    server writes them. Either way each run equals the core's simulation bit for bit."""
    address = cluster.scheduler_address.removeprefix("tcp://")
    compute = "local-dask" if where == "local-dask" else f"dask://{address}"
    specs = [{"kind": "impact", "seed": s, "impact_speed_m_s": 0.2 + 0.05 * s}
             for s in range(n_impacts)] + [{"kind": "motion", "seed": s} for s in range(2)]
    with _app(settings.model_copy(update={"compute": compute, "compute_workers": 2})) as c:
        items = _batch(c, specs)
        lab = c.app.state.lab
        assert lab.compute is not None and lab.compute.completed == len(specs)
        store = SeriesStore(settings.series_url)
        for spec, item in zip(specs, items, strict=True):
            assert item["state"] == "completed", item
            run = c.get(f"{API}/runs/{item['run_id']}").json()
            if spec["kind"] == "impact":
                ref = simulate_impact(ImpactExperiment(
                    seed=spec["seed"], impact_speed_m_s=spec["impact_speed_m_s"]))
                assert run["hic15"] == pytest.approx(ref.metrics.hic15, rel=1e-12)
                names = IMPACT_CHANNELS
            else:
                ref = simulate_motion(MotionExperiment(seed=spec["seed"]))
                assert run["tip_deflection_rms_mm"] == pytest.approx(
                    ref.metrics.tip_deflection_rms_mm, rel=1e-12)
                names = CHANNELS
            assert run["n_samples"] == ref.data.shape[0]
            assert store.files(run["kind"], run["id"]).sealed is not None
            got = store.read_all(run["kind"], run["id"], run["n_samples"], list(names))
            np.testing.assert_array_equal(got.view(np.uint32),
                                          ref.data.astype(np.float32).view(np.uint32))


def test_paced_items_stay_on_the_worker_and_metrics_only_items_keep_no_samples(settings,
                                                                               cluster):
    address = cluster.scheduler_address.removeprefix("tcp://")
    specs = [{"kind": "impact", "seed": 1, "store_series": False},
             {"kind": "impact", "seed": 2, "realtime": True},
             {"kind": "impact", "seed": 3}]
    with _app(settings.model_copy(update={"compute": f"dask://{address}"})) as c:
        items = _batch(c, specs)
        assert [it["state"] for it in items] == ["completed"] * 3
        assert c.app.state.lab.compute.completed == 2  # the paced one ran on the worker
        runs = [c.get(f"{API}/runs/{it['run_id']}").json() for it in items]
    assert runs[0]["n_samples"] == 0 and runs[0]["hic15"] == pytest.approx(
        simulate_impact(ImpactExperiment(seed=1)).metrics.hic15, rel=1e-12)
    assert not SeriesStore(settings.series_url).files("impact", runs[0]["id"]).parts
    assert runs[1]["n_samples"] == runs[2]["n_samples"] > 0
    assert runs[0]["started_at"] < runs[1]["started_at"] < runs[2]["started_at"]


def test_abort_ends_every_item_on_the_cluster(settings, cluster):
    address = cluster.scheduler_address.removeprefix("tcp://")
    specs = [{"kind": "motion", "seed": s, "settle_s": 60.0} for s in range(30)]
    with _app(settings.model_copy(update={"compute": f"dask://{address}"})) as c:
        r = c.post(f"{API}/queue/batch", json={"items": specs})
        ids = [it["id"] for it in r.json()["items"]]
        wait_item(c, ids[0], timeout_s=120, states=("running", "completed"))
        c.post(f"{API}/queue/pause")
        assert c.post(f"{API}/queue/abort").status_code == 200
        states = [wait_item(c, i, timeout_s=120, states=(
            "completed", "aborted", "queued", "failed"))["state"] for i in ids]
        assert "aborted" in states and "failed" not in states and "queued" in states
        assert c.app.state.lab.compute.in_flight == []
        for i, state in zip(ids, states, strict=True):
            if state == "aborted":
                item = c.get(f"{API}/queue/items/{i}").json()
                assert item["error"].startswith("aborted by")
                run = c.get(f"{API}/runs/{item['run_id']}").json()
                assert run["status"] == "aborted" and run["n_samples"] == 0


def test_an_abort_of_one_item_on_the_cluster_ends_it_alone(cluster, tmp_path):
    """Through the worker's public surface: four items go to the cluster as one task; one is
    aborted while it is there. It ends ``aborted`` at once without samples; the other three
    complete with theirs (the task's result for the aborted one is dropped)."""
    from vsl_lab.db.engine import make_engine, make_sessionmaker
    from vsl_lab.db.migrate import upgrade
    from vsl_lab.db.models import QueueItem, Run
    from vsl_lab.rig.simulated import SimulatedRig
    from vsl_lab.services import queue
    from vsl_lab.services.compute import DaskCompute
    from vsl_lab.services.events import EventBus
    from vsl_lab.services.worker import Worker
    from vsl_lab.specs import ImpactSpec

    url = f"sqlite:///{tmp_path / 'lab.sqlite3'}"
    upgrade(url)
    engine = make_engine(url)
    factory = make_sessionmaker(engine)
    rig = SimulatedRig()
    items = queue.submit(factory, EventBus(factory), [ImpactSpec(seed=s) for s in range(4)],
                         "test", rig.limits, 0.01, batch=True)
    ids = [it.id for it in items]
    w = Worker(factory, rig, EventBus(factory), store=SeriesStore(str(tmp_path / "series")))
    w.register()
    compute = DaskCompute(cluster.scheduler_address)
    try:
        compute.step(w)
        assert sorted(compute.in_flight) == ids  # one task of four
        assert w.abort("aborted by the test", item_id=ids[1])
        for _ in range(600):
            if not w.claims:
                break
            compute.step(w)
        assert w.claims == []
    finally:
        compute.client.close()
    with factory() as session:
        got = {i: session.get(QueueItem, i) for i in ids}
        runs = {i: session.get(Run, got[i].run_id) for i in ids}  # type: ignore[union-attr]
        assert {i: it.state for i, it in got.items()} == {  # type: ignore[union-attr]
            ids[0]: "completed", ids[1]: "aborted", ids[2]: "completed", ids[3]: "completed"}
        assert got[ids[1]].error == "aborted by the test"  # type: ignore[union-attr]
        assert runs[ids[1]].n_samples == 0  # type: ignore[union-attr]
        assert all(runs[i].n_samples > 0 for i in (ids[0], ids[2], ids[3]))  # type: ignore[union-attr]
    engine.dispose()
