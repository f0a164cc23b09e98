"""The process pool the interlock's predictions of a batch run on (one per lab process).

The predictions are CPU-bound simulations (``interlock_batch.interlock_many``); a pool of
processes runs them on every core. Its processes are spawned, never forked, because a server
process holds threads (the worker, the event bus) that a fork would copy mid-flight; each
imports the interlock and loads its compiled loops from numba's cache once, when it starts
(one small impact predicted), so that no batch's first tasks wait for that.
"""

from __future__ import annotations

import logging
import multiprocessing
import os
from concurrent.futures import ProcessPoolExecutor


def _warm() -> None:
    """Import the interlock in a new pool process and run every compiled loop of its
    predictions once (an impact test's approach, impact and move: about 20 ms). A failure
    is logged, never raised: it would break the pool, and the loops load on first use anyway."""
    from vsl_lab.services.interlock_prediction import warm_up
    from vsl_lab.specs import ImpactSpec

    try:
        warm_up(ImpactSpec(impact_speed_m_s=0.05, record_s=0.015))
    except Exception:
        logging.getLogger(__name__).exception("warming up an interlock process failed")


def interlock_executor(workers: int | None = None) -> ProcessPoolExecutor:
    """A pool of ``workers`` spawned processes (default: one per core) for the interlock."""
    n = workers or os.cpu_count() or 1
    return ProcessPoolExecutor(max_workers=n, mp_context=multiprocessing.get_context("spawn"),
                               initializer=_warm)
