"""Sweeps on any executor, a real local Dask cluster included, and in metrics-only mode."""

from __future__ import annotations

import multiprocessing
import pickle
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor

import distributed
import numpy as np
import pytest

from vsl import ImpactExperiment, MotionExperiment, simulate_impacts, simulate_many
from vsl.impact import ImpactMetrics
from vsl.sim import MotionMetrics

MOTIONS = [MotionExperiment(controller=c, seed=s, settle_s=0.1)
           for c in ("PD", "PDESO", "PDESODF") for s in (0, 1)]
IMPACTS = [ImpactExperiment(link_mode=m, covering=c, record_s=0.05)
           for m in ("CSL", "VSL") for c in ("rigid", "foam")]


def test_metrics_only_equals_the_full_results_and_is_small() -> None:
    full = simulate_many(MOTIONS, workers=1)
    metrics = simulate_many(MOTIONS, workers=1, metrics_only=True)
    assert all(isinstance(m, MotionMetrics) for m in metrics)
    assert metrics == [r.metrics for r in full]
    assert len(pickle.dumps(metrics[0])) < 2_000 < len(pickle.dumps(full[0]))
    hits = simulate_impacts(IMPACTS, workers=1, metrics_only=True)
    assert all(isinstance(m, ImpactMetrics) for m in hits)
    assert hits == [r.metrics for r in simulate_impacts(IMPACTS, workers=1)]


@pytest.mark.parametrize("make", [lambda: ThreadPoolExecutor(2),
                                  lambda: ProcessPoolExecutor(2)])
def test_any_executor_keeps_the_order_and_the_bits(make) -> None:
    serial = simulate_many(MOTIONS, workers=1)
    with make() as ex:
        got = simulate_many(MOTIONS, executor=ex)
    for a, b in zip(serial, got, strict=True):
        assert a.experiment == b.experiment
        np.testing.assert_array_equal(a.data, b.data)


def test_workers_and_executor_together_are_refused() -> None:
    with ThreadPoolExecutor(1) as ex, pytest.raises(ValueError, match="either workers or"):
        simulate_many(MOTIONS, workers=2, executor=ex)
    with pytest.raises(ValueError, match="workers must be an integer ≥ 1"):
        simulate_many(MOTIONS, workers=0)


def _sweep_in_a_daemon(queue: multiprocessing.Queue) -> None:  # type: ignore[type-arg]
    queue.put(simulate_many(MOTIONS[:2], metrics_only=True))  # workers default: every core


def test_a_sweep_inside_a_daemonic_process_runs_in_place() -> None:
    """As in a Dask worker: daemonic processes may not start a pool of their own."""
    ctx = multiprocessing.get_context("spawn")
    queue = ctx.Queue()
    proc = ctx.Process(target=_sweep_in_a_daemon, args=(queue,), daemon=True)
    proc.start()
    got = queue.get(timeout=120)
    proc.join(30)
    assert proc.exitcode == 0
    assert got == simulate_many(MOTIONS[:2], workers=1, metrics_only=True)


def test_on_a_real_local_dask_cluster() -> None:
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None, host="127.0.0.1") as cluster, \
            distributed.Client(cluster) as client:
        ex = client.get_executor()
        got = simulate_impacts(IMPACTS, executor=ex, metrics_only=True)
        assert got == simulate_impacts(IMPACTS, workers=1, metrics_only=True)
        # a sweep that itself runs inside a Dask task (a daemonic worker process)
        nested = client.submit(simulate_many, MOTIONS[:2], metrics_only=True).result()
        assert nested == simulate_many(MOTIONS[:2], workers=1, metrics_only=True)
