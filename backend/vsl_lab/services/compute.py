"""Simulated items on a Dask cluster: the worker claims them, the cluster computes them, and
each result is stored as it arrives.

With ``VSL_LAB_COMPUTE=dask://host:port`` (a running scheduler) or ``local-dask`` (a cluster of
``VSL_LAB_COMPUTE_WORKERS`` processes that the server starts on 127.0.0.1), a worker whose rig
is simulated claims the items of the queue in order and hands them to the cluster, a few per
task (``ITEMS_PER_TASK``) and up to ``ITEMS_PER_THREAD`` per cluster thread in flight. Each
task runs, for each item, the pipeline the worker runs (``services.execution``: the
interlock's check at start, then) on the very :class:`~vsl_lab.rig.simulated.SimulatedRig` the
worker would (same plant, speed supervisor and
metrics, so the same samples bit for bit). Where the store is reachable from the cluster (a
``local-dask`` cluster, or any non-local URL such as ``s3://``) the task writes each run's
sealed Parquet file itself and returns only its metrics; otherwise the samples travel back and
the server writes them. An item paced in real time, or any item of a bridged rig, still runs
on the worker's rig, one at a time. The worker, seen through
:class:`~vsl_lab.services.execution.ports.ClaimQueue` (``claim``, ``execute``, ``finish_many``),
does the claiming and recording; an aborted item (each claim has
its own flag) ends ``aborted`` at once, without samples: its task is cancelled when all of its
items are aborted, else what the task returns for it is dropped."""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from vsl.params import RigParams
from vsl_lab.rig.base import RunOutcome, RunSink, SpeedLimit
from vsl_lab.rig.simulated import SimulatedRig
from vsl_lab.services import artifacts
from vsl_lab.services.claims import Series
from vsl_lab.services.execution.context import RunContext
from vsl_lab.services.execution.pipeline import run_item
from vsl_lab.services.execution.ports import ClaimQueue
from vsl_lab.services.validation import ActiveModel

if TYPE_CHECKING:
    from distributed import Client, Future, LocalCluster

    from vsl_lab.services.claims import Claim
    from vsl_lab.settings import Settings

log = logging.getLogger(__name__)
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
    """What a cluster task needs to run items as the worker would: the pipeline's context
    (policy, model, chunk length), the simulated rig's parameters and where to store."""

    run: RunContext
    params: RigParams
    store_url: str | None
    """Where the task stores each run's series; None: it returns them."""


@dataclass
class _Simulated:
    """The executor of a cluster task: a simulated rig with the item's model as its plant."""

    params: RigParams
    chunk_seconds: float

    def run(self, spec: Any, sink: RunSink, aborted: Callable[[], bool], limit: SpeedLimit,
            model: ActiveModel) -> RunOutcome:
        rig = SimulatedRig(self.params, chunk_seconds=self.chunk_seconds, model=model.model)
        return rig.run(spec, sink, aborted, limit)


@dataclass
class _InMemory:
    """The recorder of a cluster task: samples kept in memory, then stored at ``store_url``
    by the task (sealed) or returned in :attr:`result`."""

    store_url: str | None
    keep: bool
    kind: str
    run_id: int
    result: ItemResult | None = None

    def open(self) -> RunSink:
        return _MemorySink()

    def seal(self, sink: RunSink, outcome: RunOutcome) -> RunOutcome:
        assert isinstance(sink, _MemorySink)
        data = sink.samples()
        n = data.shape[0] if self.keep else 0
        kept: np.ndarray | None = data if self.keep else None
        if self.keep and self.store_url is not None and n:
            artifacts.SeriesStore(self.store_url).write_run(self.kind, self.run_id,
                                                            sink.channels, data)
            kept = None
        self.result = ItemResult(outcome, sink.channels, sink.sample_rate_hz, n, kept)
        return outcome


def simulate_item(context: RigContext, spec: dict[str, Any], kind: str,
                  run_id: int) -> ItemResult:
    """Run one item through the pipeline on a simulated rig (in a cluster worker); store its
    series at ``context.store_url`` if given, else return them."""
    recorder = _InMemory(context.store_url, bool(spec.get("store_series", True)), kind, run_id)
    end = run_item(context.run, spec,
                   _Simulated(context.params, context.run.chunk_seconds), recorder)
    if recorder.result is None:  # refused at start
        return ItemResult(end.outcome, (), 0.0, 0, None)
    return recorder.result


def simulate_items(context: RigContext, items: list[tuple[dict[str, Any], str, int]]
                   ) -> list[ItemResult]:
    """:func:`simulate_item` for each (spec, kind, run id): one task, several items."""
    return [simulate_item(context, *item) for item in items]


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
        self._inflight: dict[Future, list[Claim]] = {}
        self._ended: set[int] = set()
        """Items on the cluster already ended (aborted) whose task has not come back."""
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
        return [c.item_id for claims in self._inflight.values() for c in claims]

    def shutdown(self, worker: ClaimQueue) -> None:
        """End what is still on the cluster (``aborted``), then close the client and cluster."""
        if self._inflight:
            self._end_aborted(worker, [f for f in self._inflight],
                              "aborted: the server shut down")
        self.client.close()
        if self.cluster is not None:
            self.cluster.close()

    # -- one turn of the worker's loop -----------------------------------------------
    def step(self, worker: ClaimQueue) -> bool:
        """One turn of the worker's loop: store what finished, hand the next items to the
        cluster (running a paced one on the rig), and wait a little for results; False (the
        worker goes on as usual) when the rig is not simulated."""
        if not isinstance(worker.rig, SimulatedRig):
            return False
        try:
            return self._step(worker)
        except Exception:  # the cluster or the database failed: log, and let the loop go on
            log.exception("the Dask compute step failed")
            time.sleep(0.5)
            return bool(self._inflight)

    def _step(self, worker: ClaimQueue) -> bool:
        if self._inflight:
            self._obey_aborts(worker)
        done = [f for f in self._inflight if f.done()]
        if done:
            self._store_all(worker, done)
        submitted = 0
        room = self.capacity - len(self.in_flight)
        while not worker.stopping and submitted < room:
            claimed = worker.claim(min(ITEMS_PER_TASK, room - submitted))
            if any(worker.runs_itself(c) for c in claimed):
                self._run_in_order(worker, claimed)  # paced ones on the rig, in queue order
                return True
            self._submit(worker, claimed)
            submitted += len(claimed)
            if len(claimed) < ITEMS_PER_TASK:
                break
        if self._inflight:
            if not submitted and not done:
                self._wait()
        elif not submitted:  # idle: wait as the worker's loop would
            worker.idle()
        return True

    def _run_in_order(self, worker: ClaimQueue, claimed: list[Claim]) -> None:
        """Items paced in real time run on the worker's rig (one at a time, as any rig
        runs them); the others go to the cluster, those after a paced one once it ended."""
        pending: list[Claim] = []
        for claim in claimed:
            if worker.runs_itself(claim):
                self._submit(worker, pending)
                pending = []
                worker.execute(claim)
            else:
                pending.append(claim)
        self._submit(worker, pending)

    def _obey_aborts(self, worker: ClaimQueue) -> None:
        """End the aborted claims on the cluster at once (``aborted``, without samples):
        a task whose items are all aborted is cancelled, and what a task still returns for
        an aborted item is dropped (``_store_all``)."""
        aborted = [f for f, claims in self._inflight.items()
                   if any(c.aborted for c in claims)]
        if aborted:
            self._end_aborted(worker, aborted, None)

    def _end_aborted(self, worker: ClaimQueue, futures: list[Future], reason: str | None) -> None:
        for future in futures:
            claims = self._inflight[future]
            if reason is not None:
                for c in claims:
                    c.abort(reason)
            for c in claims:
                if c.aborted and c.item_id not in self._ended:
                    self._ended.add(c.item_id)
                    self._end(worker, c, RunOutcome("aborted", {}, c.abort_reason or "aborted"))
            if all(c.aborted for c in claims):
                future.cancel()
                del self._inflight[future]
                self._ended.difference_update(c.item_id for c in claims)
                for c in claims:
                    self._drop_series(worker, c)

    def _wait(self) -> None:
        """Until one item on the cluster is done, or 0.1 s."""
        from distributed import wait

        try:
            wait(list(self._inflight), timeout=0.1, return_when="FIRST_COMPLETED")
        except TimeoutError:
            pass

    def _submit(self, worker: ClaimQueue, claimed: list[Claim]) -> None:
        """Hand claimed items to the cluster as one task."""
        if not claimed:
            return
        assert isinstance(worker.rig, SimulatedRig)
        store = worker.store
        shared = self.cluster is not None or not store.local
        context = RigContext(worker.run_context(), worker.rig.params,
                             store.url if shared else None)
        try:
            future = self.client.submit(simulate_items, context,
                                        [(c.spec, c.kind, c.run_id) for c in claimed],
                                        pure=False)
        except Exception as exc:  # claimed, so they must end: failed, with the reason
            log.exception("the cluster did not take a task")
            for c in claimed:
                self._end(worker, c, RunOutcome(
                    "failed", {}, f"the Dask cluster did not take it: {type(exc).__name__}: {exc}"))
            return
        self._inflight[future] = list(claimed)

    def _store_all(self, worker: ClaimQueue, done: list[Future]) -> None:
        """Store the results of finished tasks (fetched together) and end their items."""
        batches = [self._inflight.pop(f) for f in done]
        try:
            gathered: list[Any] = self.client.gather(done, errors="skip")
        except Exception:
            gathered = []
        by_key = dict(zip([f.key for f in done if f.status == "finished"], gathered,
                          strict=False))
        for future, claims in zip(done, batches, strict=True):
            results = by_key.get(future.key)
            if results is None:
                try:
                    future.result()  # the task's own error
                    exc: BaseException = RuntimeError("the cluster returned no result")
                except BaseException as error:
                    exc = error
                results = [ItemResult(RunOutcome("failed", {}, f"{type(exc).__name__}: {exc}"),
                                      (), 0.0, 0, None)] * len(claims)
            ended = [(c, r) for c, r in zip(claims, results, strict=True)
                     if c.item_id not in self._ended]
            for c in claims:
                if c.item_id in self._ended:  # aborted while it ran: its result is dropped
                    self._ended.discard(c.item_id)
                    self._drop_series(worker, c)
            if ended:
                self._store(worker, ended)

    def _store(self, worker: ClaimQueue, results: list[tuple[Claim, ItemResult]]) -> None:
        """Store each result's samples (if they came back) and end the items: one
        transaction for the records of the whole task."""
        outcomes: list[tuple[Claim, RunOutcome, ItemResult | None]] = []
        store = worker.store
        for claim, result in results:
            outcome = result.outcome
            kept: ItemResult | None = result
            if result.n_samples == 0 and not result.channels:  # refused at start, or failed
                kept = None
            elif result.samples is not None and claim.run_id is not None:
                try:
                    store.write_run(claim.kind, claim.run_id, result.channels, result.samples)
                except Exception as exc:
                    log.exception("run %s: storing its samples failed", claim.run_id)
                    outcome, kept = RunOutcome("failed", outcome.metrics,
                                               f"storing samples failed: {exc}"), None
            outcomes.append((claim, outcome, kept))
        worker.finish_many([(c, o, None if r is None else Series(
            tuple(r.channels), r.sample_rate_hz, r.n_samples)) for c, o, r in outcomes])
        self.completed += len(outcomes)

    def _drop_series(self, worker: ClaimQueue, claim: Claim) -> None:
        """Remove what a dropped task may have stored for an aborted item."""
        if claim.run_id is None or not claim.spec.get("store_series", True):
            return
        try:
            worker.store.delete_run(claim.kind, claim.run_id)
        except Exception:  # the sweep (artifacts.sweep_orphans) removes it later
            log.exception("run %s: could not remove the series of an aborted item",
                          claim.run_id)

    def _end(self, worker: ClaimQueue, claim: Claim, outcome: RunOutcome) -> None:
        self.completed += 1
        worker.finish(claim, outcome)
