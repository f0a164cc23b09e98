"""Benchmark of the motion simulator: real-time factor, sweep throughput, memory of a result.

Prints medians over repeated runs (the machine is shared and noisy). Targets (issue 2):
real-time factor ≥ 1000× on one core for the full motion test with PDESODF and every
imperfection on; a 10 s result ≤ 2 MB.

Run:  python benchmarks/bench_sim.py [--repeats N] [--sweep N]
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import time
from dataclasses import replace

from vsl import MotionExperiment, simulate_many, simulate_motion


def real_time_factor(repeats: int) -> tuple[float, float]:
    exp = MotionExperiment(controller="PDESODF")  # every imperfection on by default
    simulate_motion(exp)  # compile or load the cache
    walls = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        result = simulate_motion(exp)
        walls.append(time.perf_counter() - t0)
    sim_s = result.t[-1]
    wall = statistics.median(walls)
    return sim_s / wall, wall


def sweep_throughput(n_runs: int, workers: int) -> float:
    exps = [replace(MotionExperiment(controller=c), seed=i)
            for i in range(n_runs // 3 + 1) for c in ("PD", "PDESO", "PDESODF")][:n_runs]
    simulate_many(exps[:workers], workers=workers)  # warm the worker start-up path
    t0 = time.perf_counter()
    simulate_many(exps, workers=workers)
    return n_runs / (time.perf_counter() - t0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=30)
    parser.add_argument("--sweep", type=int, default=600, help="runs in the sweep")
    args = parser.parse_args()

    rtf, wall = real_time_factor(args.repeats)
    print(f"motion test, PDESODF, all imperfections, 1 core: {wall * 1e3:.2f} ms per "
          f"{math.pi + 2 + 1:.2f} s run → real-time factor {rtf:.0f}× (target ≥ 1000×; "
          f"median of {args.repeats})")

    serial = sweep_throughput(args.sweep, 1)
    cores = os.cpu_count() or 1
    parallel = sweep_throughput(args.sweep, cores)
    print(f"simulate_many, {args.sweep} runs: {serial:.0f} runs/s on 1 core, "
          f"{parallel:.0f} runs/s on {cores} cores (speed-up {parallel / serial:.2f}×)")

    ten = simulate_motion(MotionExperiment(settle_s=10.0 - (math.pi + 2)))
    print(f"a {ten.t[-1]:.1f} s result holds {ten.nbytes / 1e6:.2f} MB of samples "
          f"({ten.data.shape[0]} × {ten.data.shape[1]} float32; target ≤ 2 MB)")


if __name__ == "__main__":
    main()
