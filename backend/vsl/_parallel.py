"""Run a picklable function over a list of inputs in parallel, keeping the order.

On any ``concurrent.futures.Executor`` given by the caller (a ``ProcessPoolExecutor``, or a Dask
cluster's ``distributed.Client(...).get_executor()``), or on a local process pool of ``workers``
processes. Inputs go in batches, so each task carries many runs and the overhead per run stays
small. Inside a daemonic process (a Dask worker, a ``multiprocessing`` pool worker), which may
not start processes of its own, the local pool is replaced by a loop in that process.
"""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Callable, Sequence
from concurrent.futures import Executor, ProcessPoolExecutor
from typing import Any, TypeVar

from vsl._validate import InvalidParameter

T = TypeVar("T")


def _run_batch(fn: Callable[[Any], T], batch: Sequence[Any]) -> list[T]:
    return [fn(x) for x in batch]


def _batches(items: Sequence[Any], n_batches: int) -> list[Sequence[Any]]:
    size = max(1, -(-len(items) // n_batches))
    return [items[i:i + size] for i in range(0, len(items), size)]


def parallel_map(fn: Callable[[Any], T], items: Sequence[Any], workers: int | None = None,
                 executor: Executor | None = None) -> list[T]:
    """``[fn(x) for x in items]`` on ``executor``, or on ``workers`` local processes (default:
    every core; 1: in this process)."""
    if executor is not None:
        if workers is not None:
            raise InvalidParameter("workers", "give either workers or executor, not both")
        # several batches per worker keep a cluster busy to the end; order is kept by futures
        n_batches = max(1, min(len(items), 4 * _executor_width(executor)))
        futures = [executor.submit(_run_batch, fn, b) for b in _batches(items, n_batches)]
        return [r for f in futures for r in f.result()]
    n_workers = (os.cpu_count() or 1) if workers is None else workers
    if not isinstance(n_workers, int) or isinstance(n_workers, bool) or n_workers < 1:
        raise InvalidParameter("workers", f"workers must be an integer ≥ 1, got {workers!r}")
    if n_workers == 1 or len(items) <= 1 or multiprocessing.current_process().daemon:
        return [fn(x) for x in items]
    n_workers = min(n_workers, len(items))
    with ProcessPoolExecutor(max_workers=n_workers) as pool:
        futures = [pool.submit(_run_batch, fn, b) for b in _batches(items, 4 * n_workers)]
        return [r for f in futures for r in f.result()]


def _executor_width(executor: Executor) -> int:
    """How many tasks the executor runs at once, as far as it says (else the local cores)."""
    width = getattr(executor, "_max_workers", None)  # concurrent.futures pools
    if isinstance(width, int) and width > 0:
        return width
    client = getattr(executor, "_client", None)  # distributed's ClientExecutor
    if client is not None:
        try:
            return max(1, sum(client.nthreads().values()))
        except Exception:  # a client that cannot say: fall back
            pass
    return os.cpu_count() or 1
