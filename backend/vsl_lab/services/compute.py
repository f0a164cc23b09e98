"""Simulated items on a Dask cluster: the worker claims them, the cluster computes them, and
each result is stored as it arrives.

With ``VSL_LAB_COMPUTE=dask://host:port`` (a running scheduler) or ``local-dask`` (a cluster of
``VSL_LAB_COMPUTE_WORKERS`` processes that the server starts on 127.0.0.1), a worker whose rig
is simulated hands the items at the head of the queue that need no pacing (``realtime`` false)
to the cluster, up to two per cluster thread at a time, in queue order. Each task runs the very
:class:`~vsl_lab.rig.simulated.SimulatedRig` the worker would (same plant, speed supervisor and
metrics, so the same samples bit for bit), after the same interlock check at start. Where the
store is reachable from the cluster (a ``local-dask`` cluster, or any non-local URL such as
``s3://``) the task writes the run's sealed Parquet file itself and returns only its metrics;
otherwise the samples travel back and the server writes them. A bridged rig, or an item paced
in real time, still runs in the worker, one at a time. ``abort`` cancels every item on the
cluster (each ends ``aborted``, without samples).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from pydantic import TypeAdapter
from sqlalchemy import select

from vsl.params import RigParams
from vsl_lab.db.models import QueueItem, Run
from vsl_lab.errors import Invalid
from vsl_lab.rig.base import RunOutcome, RunSink, SpeedLimit
from vsl_lab.rig.simulated import SimulatedRig
from vsl_lab.services import artifacts
from vsl_lab.services.validation import check_spec, speed_limit_for
from vsl_lab.specs import ExperimentSpec

if TYPE_CHECKING:
    from distributed import Client, Future, LocalCluster

    from vsl_lab.services.worker import Worker
    from vsl_lab.settings import Settings

log = logging.getLogger(__name__)
SPEC: TypeAdapter[Any] = TypeAdapter(ExperimentSpec)
TASKS_PER_THREAD = 2
"""Items in flight per cluster thread: one computing, one queued behind it."""


class _MemorySink(RunSink):
    """Keeps a run's samples in memory (on a cluster worker)."""

    def __init__(self) -> None:
        self.channels: tuple[str, ...] = ()
        self.sample_rate_hz = 0.0
        self.blocks: list[np.ndarray] = []

    def begin(self, channels: tuple[str, ...], sample_rate_hz: float,
              expected_samples: int) -> None:
        self.channels, self.sample_rate_hz = tuple(channels), float(sample_rate_hz)

    def write(self, samples: np.ndarray) -> None:
        self.blocks.append(np.asarray(samples, dtype=np.float32))

    def progress(self, fraction: float, live: dict[str, float]) -> None:
        pass

    def samples(self) -> np.ndarray:
        if not self.blocks:
            return np.zeros((0, len(self.channels)), dtype=np.float32)
        return np.concatenate(self.blocks)


@dataclass
class ItemResult:
    """What a cluster task returns: the outcome, the run's channels and rate, the number of
    samples, and the samples themselves unless the task stored them (or none were kept)."""

    outcome: RunOutcome
    channels: tuple[str, ...]
    sample_rate_hz: float
    n_samples: int
    samples: np.ndarray | None


def simulate_item(spec: dict[str, Any], params: RigParams, limit: SpeedLimit,
                  chunk_seconds: float, kind: str, run_id: int,
                  store_url: str | None) -> ItemResult:
    """Run one item on a simulated rig (in a cluster worker); store its series at
    ``store_url`` if given, else return them."""
    rig = SimulatedRig(params, chunk_seconds=chunk_seconds)
    sink = _MemorySink()
    outcome = rig.run(SPEC.validate_python(spec), sink, lambda: False, limit)
    data = sink.samples()
    if not spec.get("store_series", True):
        return ItemResult(outcome, sink.channels, sink.sample_rate_hz, 0, None)
    if store_url is not None and data.shape[0]:
        artifacts.SeriesStore(store_url).write_run(kind, run_id, sink.channels, data)
        return ItemResult(outcome, sink.channels, sink.sample_rate_hz, data.shape[0], None)
    return ItemResult(outcome, sink.channels, sink.sample_rate_hz, data.shape[0], data)


@dataclass
class _InFlight:
    item_id: int
    run_id: int
    kind: str


class DaskCompute:
    """A Dask client (and, for ``local-dask``, its cluster) that runs simulated items."""

    def __init__(self, address: str | None = None, n_workers: int = 2) -> None:
        from distributed import Client, LocalCluster

        self.cluster: LocalCluster | None = None
        if address is None:
            self.cluster = LocalCluster(n_workers=n_workers, threads_per_worker=1,
                                        processes=True, host="127.0.0.1",
                                        dashboard_address=None)
            self.client: Client = Client(self.cluster)
        else:
            self.client = Client(address)
        self._inflight: dict[Future, _InFlight] = {}
        self.completed = 0
        """Items whose results came back from the cluster (whatever their outcome)."""

    @classmethod
    def from_settings(cls, settings: Settings) -> DaskCompute | None:
        if settings.compute is None:
            return None
        if settings.compute == "local-dask":
            return cls(None, settings.compute_workers)
        return cls("tcp://" + settings.compute.removeprefix("dask://"))

    @property
    def capacity(self) -> int:
        return TASKS_PER_THREAD * max(1, sum(self.client.nthreads().values()))

    @property
    def in_flight(self) -> list[int]:
        """The ids of the items on the cluster now."""
        return [f.item_id for f in self._inflight.values()]

    def shutdown(self, worker: Worker) -> None:
        """End what is still on the cluster (``aborted``), then close the client and cluster."""
        if self._inflight:
            self._cancel_all(worker, "aborted: the server shut down")
        self.client.close()
        if self.cluster is not None:
            self.cluster.close()

    # -- one turn of the worker's loop -----------------------------------------------
    def step(self, worker: Worker) -> bool:
        """Store what finished, hand more items to the cluster, and wait a little for results;
        False when there is nothing for the cluster, so the worker goes on as usual."""
        if not isinstance(worker.rig, SimulatedRig):
            return False
        try:
            return self._step(worker)
        except Exception:  # the cluster or the database failed: log, and let the loop go on
            log.exception("the Dask compute step failed")
            worker._stop.wait(0.5)
            return bool(self._inflight)

    def _step(self, worker: Worker) -> bool:
        stopping = worker._stop.is_set()
        if self._inflight and (worker._abort.is_set() or stopping):
            reason = ("aborted: the server shut down" if stopping
                      else worker._abort_reason or "aborted")
            self._cancel_all(worker, reason)
            return True
        for future in [f for f in self._inflight if f.done()]:
            self._store(worker, future, self._inflight.pop(future))
        submitted, head = 0, self._head(worker)
        while not stopping and len(self._inflight) < self.capacity and head == "ours":
            item_id = worker._claim()
            if item_id is None:  # paused, held, or taken by another worker
                break
            if not self._submit(worker, item_id):  # claimed by a race: not ours after all
                worker._execute(item_id)
                return True
            submitted += 1
            head = self._head(worker)
        worker.current_item_id = self.in_flight[-1] if self._inflight else None
        if self._inflight:
            if not submitted:
                self._wait()
            return True
        if head == "local" and submitted == 0:
            return False  # a paced item: the worker runs it
        if not submitted:  # idle: wait as the worker's loop would
            worker._wake.wait(0.25)
            worker._wake.clear()
        return True

    def _wait(self) -> None:
        """Until one item on the cluster is done, or 0.1 s."""
        from distributed import wait

        try:
            wait(list(self._inflight), timeout=0.1, return_when="FIRST_COMPLETED")
        except TimeoutError:
            pass

    @staticmethod
    def _head(worker: Worker) -> str | None:
        """The next queued item: ``ours`` (for the cluster), ``local`` (paced in real time, for
        the worker's rig), or None (the queue is empty)."""
        with worker.factory() as session:
            spec = session.scalar(select(QueueItem.spec).where(QueueItem.state == "queued")
                                  .order_by(QueueItem.position).limit(1))
        if spec is None:
            return None
        return "local" if spec.get("realtime", False) else "ours"

    def _submit(self, worker: Worker, item_id: int) -> bool:
        with worker.factory() as session:
            item = session.get(QueueItem, item_id)
            assert item is not None and item.run_id is not None
            raw, run_id, kind = dict(item.spec), item.run_id, item.kind
        if raw.get("realtime", False):
            return False
        spec = SPEC.validate_python(raw)
        try:  # defence in depth, as in the worker
            check_spec(spec, worker.rig.limits, worker.hic_max, bounds=worker.bounds)
        except Invalid as exc:
            worker._finish(item_id, run_id, RunOutcome(
                "failed", {}, f"refused at start by the safety interlock: {exc.message}"))
            return True
        limit = speed_limit_for(spec, worker.rig.limits, worker.hic_max, worker.speed_margin)
        store = artifacts.store_of(worker.factory)
        shared = self.cluster is not None or not store.local
        assert isinstance(worker.rig, SimulatedRig)
        future = self.client.submit(simulate_item, raw, worker.rig.params, limit,
                                    worker.chunk_seconds, kind, run_id,
                                    store.url if shared else None, pure=False)
        self._inflight[future] = _InFlight(item_id, run_id, kind)
        return True

    def _store(self, worker: Worker, future: Future, item: _InFlight) -> None:
        try:
            result: ItemResult = future.result()
            outcome = result.outcome
            if result.samples is not None:
                artifacts.store_of(worker.factory).write_run(item.kind, item.run_id,
                                                             result.channels, result.samples)
            with worker.factory.begin() as session:
                run = session.get(Run, item.run_id)
                assert run is not None
                run.channels, run.sample_rate_hz = list(result.channels), result.sample_rate_hz
                run.n_samples = result.n_samples
        except Exception as exc:
            log.exception("run %s failed on the cluster", item.run_id)
            outcome = RunOutcome("failed", {}, f"{type(exc).__name__}: {exc}")
        self.completed += 1
        self._finish(worker, item, outcome)

    def _cancel_all(self, worker: Worker, reason: str) -> None:
        self.client.cancel(list(self._inflight))
        for item in self._inflight.values():
            self._finish(worker, item, RunOutcome("aborted", {}, reason))
        self._inflight.clear()
        worker.current_item_id = None

    @staticmethod
    def _finish(worker: Worker, item: _InFlight, outcome: RunOutcome) -> None:
        for attempt in range(5):  # the final status must land, or recovery marks it
            try:
                worker._finish(item.item_id, item.run_id, outcome)
                return
            except Exception as exc:
                log.exception("run %s: storing its end failed (attempt %d)", item.run_id,
                              attempt + 1)
                outcome = RunOutcome("failed", {}, f"storing the run failed: {exc}")
