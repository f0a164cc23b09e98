"""Benchmark of the safety code: exact HIC15 of a 1 s record, impact simulations per second,
and the submission interlock's throughput on a batch.

Targets: HIC15 of a 1 s record at 20 kS/s in ≤ 5 ms, exact (issue 3); the interlock checks a
batch of 400 distinct specs (motions with VC and seed varied, one in four an impact) at
≥ 200 specs/s on 2 cores (issue 20.8). Prints medians.

Run:  python benchmarks/bench_safety.py [--repeats N] [--sweep N] [--batch N]
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from concurrent.futures import Executor

import numpy as np

from vsl.impact import ImpactExperiment, simulate_impact, simulate_impacts
from vsl.safety import hic
from vsl_lab.rig.base import RigLimits
from vsl_lab.services import validation
from vsl_lab.services.interlock_pool import interlock_executor
from vsl_lab.specs import ImpactSpec, MotionSpec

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


def interlock_batch(n: int, offset: int = 0) -> list[MotionSpec | ImpactSpec]:
    """``n`` distinct specs the interlock accepts: motions with VC in [0.3, 0.95] rad/s and
    their own seed, every fourth an impact at 0.1 to 0.25 m/s (``offset`` shifts the seeds, so
    that no repeat finds the previous one's results remembered)."""
    specs: list[MotionSpec | ImpactSpec] = []
    for i in range(n):
        f = i / max(1, n - 1)
        if i % 4 == 3:
            specs.append(ImpactSpec(impact_speed_m_s=round(0.1 + 0.15 * f, 4),
                                    link_mode="VSL" if i % 8 == 3 else "CSL", seed=offset + i))
        else:
            specs.append(MotionSpec(v_max_rad_s=round(0.3 + 0.65 * f, 4), seed=offset + i))
    return specs


def time_interlock(n: int, repeats: int, executor: Executor | None) -> tuple[float, int]:
    """Median specs/s of ``validation.batch_errors`` (every item's checks and interlock) on
    a fresh batch of ``n`` distinct specs, its predictions on ``executor`` (None: in this
    process), and how many items the last batch refused."""
    warm = interlock_batch(4 * (os.cpu_count() or 1), offset=10**9)
    validation.batch_errors(warm, RigLimits(), 0.01, executor=executor)
    rates, cpu, cores, refused = [], [], [], 0
    for r in range(repeats):
        specs = interlock_batch(n, offset=(r + 1) * 100_000)
        t0, c0 = time.perf_counter(), _cpu_s(executor)
        errors = validation.batch_errors(specs, RigLimits(), 0.01, executor=executor)
        wall, used = time.perf_counter() - t0, _cpu_s(executor) - c0
        rates.append(n / wall)
        cpu.append(n / used)
        cores.append(used / wall)
        refused = sum(1 for e in errors if e)
    # what a core does, whatever else the machine runs
    where = "in one process" if executor is None else "on the pool"
    print(f"  {where}: {statistics.median(cpu):.0f} specs per CPU-second of "
          f"{'the process' if executor is None else 'its workers'}, which had "
          f"{statistics.median(cores):.2f} of the machine's cores")
    return statistics.median(rates), refused


def _cpu_s(executor: Executor | None) -> float:
    """CPU time [s] of this process (no executor) or of the pool's worker processes."""
    if executor is None:
        return time.process_time()
    import psutil  # the pool's processes are this one's children

    return sum(sum(p.cpu_times()[:2]) for p in psutil.Process().children(recursive=True))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=50)
    parser.add_argument("--sweep", type=int, default=200, help="impact runs in the sweep")
    parser.add_argument("--batch", type=int, default=400, help="specs in the interlock batch")
    parser.add_argument("--only-interlock", action="store_true",
                        help="measure only the interlock's batch throughput")
    args = parser.parse_args()

    one, _ = time_interlock(args.batch, 3, None)
    with interlock_executor(os.cpu_count() or 1) as pool:
        many, refused = time_interlock(args.batch, 3, pool)
    print(f"interlock, batch of {args.batch} distinct specs (1 in 4 an impact; {refused} "
          f"refused): {one:.0f} specs/s in one process, {many:.0f} specs/s on a pool of "
          f"{os.cpu_count()} (median of 3; target ≥ 200 specs/s on 2 cores)")
    if args.only_interlock:
        return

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
