"""The process pool the interlock's predictions of a batch run on (one per lab process).

The predictions are CPU-bound simulations (``validation.interlock_many``); a pool of
processes runs them on every core. Its processes are spawned, never forked, because a server
process holds threads (the worker, the event bus) that a fork would copy mid-flight; each
imports the interlock once (and loads the compiled loops from numba's cache) when it starts.
"""

from __future__ import annotations

import multiprocessing
import os
from concurrent.futures import ProcessPoolExecutor


def _warm() -> None:
    """Import the interlock in a new pool process, so that its first task does not wait."""
    from vsl_lab.services import validation  # noqa: F401


def interlock_executor(workers: int | None = None) -> ProcessPoolExecutor:
    """A pool of ``workers`` spawned processes (default: one per core) for the interlock."""
    n = workers or os.cpu_count() or 1
    return ProcessPoolExecutor(max_workers=n, mp_context=multiprocessing.get_context("spawn"),
                               initializer=_warm)
