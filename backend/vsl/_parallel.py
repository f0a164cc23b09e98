"""Run a picklable function over a list of inputs in worker processes, keeping the order."""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from typing import Any, TypeVar

from vsl._validate import InvalidParameter

T = TypeVar("T")


def parallel_map(fn: Callable[[Any], T], items: Sequence[Any], workers: int | None) -> list[T]:
    """``[fn(x) for x in items]`` on ``workers`` processes (default: every core; 1: in-process)."""
    n_workers = (os.cpu_count() or 1) if workers is None else int(workers)
    if n_workers < 1:
        raise InvalidParameter("workers", f"workers must be ≥ 1, got {workers}")
    if n_workers == 1 or len(items) <= 1:
        return [fn(x) for x in items]
    with ProcessPoolExecutor(max_workers=min(n_workers, len(items))) as pool:
        chunk = max(1, len(items) // (4 * n_workers))
        return list(pool.map(fn, items, chunksize=chunk))
