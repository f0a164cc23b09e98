"""The process pool the interlock's predictions of a batch run on (one per lab process).

The predictions are CPU-bound simulations (``interlock_batch.interlock_many``); a pool of
processes runs them on every core. Its processes are spawned, never forked, because a server
process holds threads (the worker, the event bus) that a fork would copy mid-flight; each
imports the interlock and loads its compiled loops from numba's cache once, when it starts
(one small impact predicted), so that no batch's first tasks wait for that.

A pool process outlives a parent killed hard (SIGKILL, the OOM killer): nothing tells it,
and it would wait for tasks forever. Each one watches its parent and exits when it is gone.
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import threading
import time
from concurrent.futures import ProcessPoolExecutor

PARENT_POLL_S = 0.5
"""How often a pool process checks that the process that started it still runs [s]."""


def _start(parent_pid: int) -> None:
    """A new pool process: watch the parent, then warm the interlock."""
    threading.Thread(target=_exit_with, args=(parent_pid,), name="parent-watch",
                     daemon=True).start()
    _warm()


def _exit_with(parent_pid: int) -> None:
    """Exit this process once its parent ``parent_pid`` has died (it is re-parented)."""
    while os.getppid() == parent_pid:
        time.sleep(PARENT_POLL_S)
    os._exit(0)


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
                               initializer=_start, initargs=(os.getpid(),))
