"""Compile every numba kernel the suite uses into the on-disk cache (``vsl._jit``), once.

``tests/conftest.py`` runs this in a subprocess before xdist's workers start, so that they
find a warm cache instead of compiling the same kernels side by side and racing to write
them. A lock file in the cache's folder keeps two test sessions on one machine (each with its
own workers) from doing it at the same time; the second finds it done and returns in ~1 s.
"""

from __future__ import annotations

import fcntl
import os

import numba
import numpy as np

import vsl._jit  # noqa: F401 - sets numba.config.CACHE_DIR
from vsl import (
    ImpactExperiment,
    MotionExperiment,
    MotionStepper,
    SpeedSupervisor,
    hic,
    simulate_impact,
    simulate_motion,
)


def warm() -> None:
    simulate_motion(MotionExperiment())
    simulate_motion(MotionExperiment(controller="PD"))
    simulate_impact(ImpactExperiment())
    MotionStepper(MotionExperiment(), supervisor=SpeedSupervisor(trip_rad_s=0.3))
    hic(np.full(400, 10.0), 10_000.0)


def main() -> None:
    cache = numba.config.CACHE_DIR  # type: ignore[attr-defined]
    os.makedirs(cache, exist_ok=True)
    with open(os.path.join(cache, ".warm-lock"), "a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        warm()


if __name__ == "__main__":
    main()
