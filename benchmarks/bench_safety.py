"""Benchmark of the safety code: exact HIC15 of a 1 s record, and impact simulations per second.

Target (issue 3): HIC15 of a 1 s record at 20 kS/s in ≤ 5 ms, exact. Prints medians.

Run:  python benchmarks/bench_safety.py [--repeats N] [--sweep N]
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import numpy as np

from vsl.impact import ImpactExperiment, simulate_impact, simulate_impacts
from vsl.safety import hic

FS = 20_000.0


def time_hic(signal: np.ndarray, repeats: int) -> float:
    hic(signal, FS)  # compile or load the cache
    walls = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        hic(signal, FS)
        walls.append(time.perf_counter() - t0)
    return statistics.median(walls)


def impact_record() -> np.ndarray:
    """A simulated rigid impact at 0.5 m/s, placed in 1 s of 0.05 g sensor noise."""
    r = simulate_impact(ImpactExperiment(impact_speed_m_s=0.5, record_s=0.5))
    rng = np.random.default_rng(0)
    record = np.abs(rng.normal(0.0, 0.05, int(FS) + 1))
    record[2000:2000 + r.head_accel_g.size] += r.head_accel_g
    return record


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=50)
    parser.add_argument("--sweep", type=int, default=200, help="impact runs in the sweep")
    args = parser.parse_args()

    t_imp = time_hic(impact_record(), args.repeats)
    noise = np.abs(np.random.default_rng(1).normal(0.0, 50.0, int(FS) + 1))
    t_noise = time_hic(noise, max(5, args.repeats // 5))
    print(f"HIC15, 1 s at 20 kS/s, exact: impact record {t_imp * 1e3:.2f} ms (target ≤ 5 ms); "
          f"worst case, white noise {t_noise * 1e3:.1f} ms (median)")

    speeds = np.linspace(0.1, 0.5, args.sweep)
    exps = [ImpactExperiment(link_mode="VSL" if i % 2 else "CSL", impact_speed_m_s=float(v))
            for i, v in enumerate(speeds)]
    simulate_impact(exps[0])
    rates = {}
    for workers in sorted({1, os.cpu_count() or 1}):
        t0 = time.perf_counter()
        simulate_impacts(exps, workers=workers)
        rates[workers] = len(exps) / (time.perf_counter() - t0)
    line = ", ".join(f"{r:.0f}/s on {w} core{'s' if w > 1 else ''}" for w, r in rates.items())
    print(f"impact simulations (speed sweep of {len(exps)}): {line}")


if __name__ == "__main__":
    main()
