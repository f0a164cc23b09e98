"""Simulated items on a Dask cluster: the worker claims them, the cluster computes them, and
each result is stored as it arrives.

With ``VSL_LAB_COMPUTE=dask://host:port`` (a running scheduler) or ``local-dask`` (a cluster of
``VSL_LAB_COMPUTE_WORKERS`` processes that the server starts on 127.0.0.1), a worker whose rig
is simulated claims the items of the queue in order and hands them to the cluster, a few per
task (``ITEMS_PER_TASK``) and up to ``ITEMS_PER_THREAD`` per cluster thread in flight. Each
task runs, for each item, the interlock's check at start and then the very
:class:`~vsl_lab.rig.simulated.SimulatedRig` the worker would (same plant, speed supervisor and
metrics, so the same samples bit for bit). Where the store is reachable from the cluster (a
``local-dask`` cluster, or any non-local URL such as ``s3://``) the task writes each run's
sealed Parquet file itself and returns only its metrics; otherwise the samples travel back and
the server writes them. An item paced in real time, or any item of a bridged rig, still runs
on the worker's rig, one at a time. ``abort`` cancels every item on the cluster (each ends
``aborted``, without samples)."""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from pydantic import TypeAdapter

from vsl.params import RigParams
from vsl_lab.db.models import QueueItem, Run
from vsl_lab.errors import Invalid
from vsl_lab.rig.base import RigLimits, RunOutcome, RunSink
from vsl_lab.rig.simulated import SimulatedRig
from vsl_lab.services import artifacts
from vsl_lab.services.validation import RunBounds, check_spec, speed_limit_for
from vsl_lab.specs import ExperimentSpec

if TYPE_CHECKING:
    from distributed import Client, Future, LocalCluster

    from vsl_lab.services.worker import Worker
    from vsl_lab.settings import Settings

log = logging.getLogger(__name__)
SPEC: TypeAdapter[Any] = TypeAdapter(ExperimentSpec)
ITEMS_PER_THREAD = 8
"""Items in flight per cluster thread: enough queued behind the running ones that the cluster
keeps busy while the server stores results."""
THREADS_REFRESH_S = 5.0
ITEMS_PER_TASK = 4
"""Items one task runs (results come back, and are stored, a task at a time): fewer tasks
mean less work for the scheduler and the server, which share its cores."""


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


@dataclass(frozen=True)
class RigContext:
    """What a cluster task needs to run items as the worker would."""

    params: RigParams
    limits: RigLimits
    hic_max: float
    bounds: RunBounds | None
    speed_margin: float
    chunk_seconds: float
    store_url: str | None
    """Where the task stores each run's series; None: it returns them."""


def simulate_item(context: RigContext, spec: dict[str, Any], kind: str,
                  run_id: int) -> ItemResult:
    """Run one item on a simulated rig (in a cluster worker), after the interlock's check at
    start; store its series at ``context.store_url`` if given, else return them."""
    parsed = SPEC.validate_python(spec)
    try:  # defence in depth, as in the worker
        check_spec(parsed, context.limits, context.hic_max, bounds=context.bounds)
    except Invalid as exc:
        return ItemResult(RunOutcome("failed", {}, "refused at start by the safety interlock: "
                                     f"{exc.message}"), (), 0.0, 0, None)
    limit = speed_limit_for(parsed, context.limits, context.hic_max, context.speed_margin)
    rig = SimulatedRig(context.params, chunk_seconds=context.chunk_seconds)
    sink = _MemorySink()
    outcome = rig.run(parsed, sink, lambda: False, limit)
    data = sink.samples()
    if not spec.get("store_series", True):
        return ItemResult(outcome, sink.channels, sink.sample_rate_hz, 0, None)
    if context.store_url is not None and data.shape[0]:
        artifacts.SeriesStore(context.store_url).write_run(kind, run_id, sink.channels, data)
        return ItemResult(outcome, sink.channels, sink.sample_rate_hz, data.shape[0], None)
    return ItemResult(outcome, sink.channels, sink.sample_rate_hz, data.shape[0], data)


def simulate_items(context: RigContext, items: list[tuple[dict[str, Any], str, int]]
                   ) -> list[ItemResult]:
    """:func:`simulate_item` for each (spec, kind, run id): one task, several items."""
    return [simulate_item(context, *item) for item in items]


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
        self._inflight: dict[Future, list[_InFlight]] = {}
        self.completed = 0
        """Items handed to the cluster that have ended (whatever their outcome)."""
        self._threads, self._threads_at = 1, -float("inf")

    @classmethod
    def from_settings(cls, settings: Settings) -> DaskCompute | None:
        if settings.compute is None:
            return None
        if settings.compute == "local-dask":
            return cls(None, settings.compute_workers)
        return cls("tcp://" + settings.compute.removeprefix("dask://"))

    @property
    def capacity(self) -> int:
        """Items in flight at most: ``ITEMS_PER_THREAD`` per cluster thread (asked of the
        scheduler at most every ``THREADS_REFRESH_S``, as workers come and go)."""
        now = time.monotonic()
        if now - self._threads_at > THREADS_REFRESH_S:
            self._threads = max(1, sum(self.client.nthreads().values()))
            self._threads_at = now
        return ITEMS_PER_THREAD * self._threads

    @property
    def in_flight(self) -> list[int]:
        """The ids of the items on the cluster now."""
        return [it.item_id for items in self._inflight.values() for it in items]

    def shutdown(self, worker: Worker) -> None:
        """End what is still on the cluster (``aborted``), then close the client and cluster."""
        if self._inflight:
            self._cancel_all(worker, "aborted: the server shut down")
        self.client.close()
        if self.cluster is not None:
            self.cluster.close()

    # -- one turn of the worker's loop -----------------------------------------------
    def step(self, worker: Worker) -> bool:
        """One turn of the worker's loop: store what finished, hand the next items to the
        cluster (running a paced one on the rig), and wait a little for results; False (the
        worker goes on as usual) when the rig is not simulated."""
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
        done = [f for f in self._inflight if f.done()]
        if done:
            self._store_all(worker, done)
        submitted = 0
        room = self.capacity - len(self.in_flight)
        while not stopping and submitted < room and not worker._abort.is_set():
            claimed: list[tuple[_InFlight, dict[str, Any]]] = []
            while len(claimed) < min(ITEMS_PER_TASK, room - submitted):
                item_id = worker._claim()
                if item_id is None:  # empty, paused, held, or taken by another worker
                    break
                item, spec = self._load(worker, item_id)
                if spec.get("realtime", False):  # paced in real time: the rig's own
                    self._submit(worker, claimed)
                    worker._execute(item_id)
                    return True
                claimed.append((item, spec))
            self._submit(worker, claimed)
            submitted += len(claimed)
            if len(claimed) < ITEMS_PER_TASK:
                break
        worker.current_item_id = self.in_flight[-1] if self._inflight else None
        if self._inflight:
            if not submitted and not done:
                self._wait()
        elif not submitted:  # idle: wait as the worker's loop would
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
    def _load(worker: Worker, item_id: int) -> tuple[_InFlight, dict[str, Any]]:
        with worker.factory() as session:
            item = session.get(QueueItem, item_id)
            assert item is not None and item.run_id is not None
            return _InFlight(item_id, item.run_id, item.kind), dict(item.spec)

    def _submit(self, worker: Worker, claimed: list[tuple[_InFlight, dict[str, Any]]]) -> None:
        """Hand claimed items to the cluster as one task."""
        if not claimed:
            return
        assert isinstance(worker.rig, SimulatedRig)
        store = artifacts.store_of(worker.factory)
        shared = self.cluster is not None or not store.local
        context = RigContext(worker.rig.params, worker.rig.limits, worker.hic_max,
                             worker.bounds, worker.speed_margin, worker.chunk_seconds,
                             store.url if shared else None)
        try:
            future = self.client.submit(simulate_items, context,
                                        [(spec, it.kind, it.run_id) for it, spec in claimed],
                                        pure=False)
        except Exception as exc:  # claimed, so they must end: failed, with the reason
            log.exception("the cluster did not take a task")
            for it, _ in claimed:
                self._end(worker, it, RunOutcome(
                    "failed", {}, f"the Dask cluster did not take it: {type(exc).__name__}: {exc}"))
            return
        self._inflight[future] = [it for it, _ in claimed]

    def _store_all(self, worker: Worker, done: list[Future]) -> None:
        """Store the results of finished tasks (fetched together) and end their items."""
        batches = [self._inflight.pop(f) for f in done]
        try:
            gathered: list[Any] = self.client.gather(done, errors="skip")
        except Exception:
            gathered = []
        by_key = dict(zip([f.key for f in done if f.status == "finished"], gathered,
                          strict=False))
        for future, items in zip(done, batches, strict=True):
            results = by_key.get(future.key)
            if results is None:
                try:
                    future.result()  # the task's own error
                    exc: BaseException = RuntimeError("the cluster returned no result")
                except BaseException as error:
                    exc = error
                for item in items:
                    self._end(worker, item, RunOutcome("failed", {},
                                                       f"{type(exc).__name__}: {exc}"))
                continue
            for item, result in zip(items, results, strict=True):
                self._store(worker, item, result)

    def _store(self, worker: Worker, item: _InFlight, result: ItemResult) -> None:
        outcome = result.outcome
        try:
            if result.n_samples == 0 and not result.channels:  # refused at start
                self._end(worker, item, outcome)
                return
            if result.samples is not None:
                artifacts.store_of(worker.factory).write_run(item.kind, item.run_id,
                                                             result.channels, result.samples)
            with worker.factory.begin() as session:
                run = session.get(Run, item.run_id)
                assert run is not None
                run.channels, run.sample_rate_hz = list(result.channels), result.sample_rate_hz
                run.n_samples = result.n_samples
        except Exception as exc:
            log.exception("run %s: storing its result failed", item.run_id)
            outcome = RunOutcome("failed", outcome.metrics, f"storing samples failed: {exc}")
        self._end(worker, item, outcome)

    def _cancel_all(self, worker: Worker, reason: str) -> None:
        self.client.cancel(list(self._inflight))
        for items in self._inflight.values():
            for item in items:
                self._end(worker, item, RunOutcome("aborted", {}, reason))
        self._inflight.clear()
        worker.current_item_id = None

    def _end(self, worker: Worker, item: _InFlight, outcome: RunOutcome) -> None:
        self.completed += 1
        for attempt in range(5):  # the final status must land, or recovery marks it
            try:
                worker._finish(item.item_id, item.run_id, outcome)
                return
            except Exception as exc:
                log.exception("run %s: storing its end failed (attempt %d)", item.run_id,
                              attempt + 1)
                outcome = RunOutcome("failed", {}, f"storing the run failed: {exc}")
