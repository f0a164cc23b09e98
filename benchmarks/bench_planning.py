"""Benchmark of the rest-to-rest planner against Ruckig, side by side in one run.

Prints the median time of one ``plan_rest_to_rest`` call and of Ruckig computing the same plan
(a fresh ``InputParameter``/``Trajectory`` per call, as a caller without reuse would, and the
reused-objects lower bound), their ratio (target ≤ 2), and the batch form's plans per second.

Run:  python benchmarks/bench_planning.py [--repeats N]
"""

from __future__ import annotations

import argparse
import math
import statistics
import timeit

import numpy as np
import ruckig

from vsl.planning import plan_durations, plan_rest_to_rest

DISTANCE, V, A, J = math.pi, 1.0, 1.0, 1.0


def ruckig_fresh() -> float:
    inp = ruckig.InputParameter(1)
    inp.current_position, inp.current_velocity, inp.current_acceleration = [0.0], [0.0], [0.0]
    inp.target_position, inp.target_velocity, inp.target_acceleration = [DISTANCE], [0.0], [0.0]
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = [V], [A], [J]
    traj = ruckig.Trajectory(1)
    ruckig.Ruckig(1).calculate(inp, traj)
    return float(traj.duration)


def per_call_us(fn: object, number: int, repeats: int) -> float:
    times = [timeit.timeit(fn, number=number) / number for _ in range(repeats)]  # type: ignore
    return statistics.median(times) * 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=15)
    args = parser.parse_args()
    ours = plan_rest_to_rest(DISTANCE, V, A, J)
    assert abs(ours.duration_s - ruckig_fresh()) < 1e-9  # the same plan
    otg, inp, traj = ruckig.Ruckig(1), ruckig.InputParameter(1), ruckig.Trajectory(1)
    inp.current_position, inp.current_velocity, inp.current_acceleration = [0.0], [0.0], [0.0]
    inp.target_position, inp.target_velocity, inp.target_acceleration = [DISTANCE], [0.0], [0.0]
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = [V], [A], [J]

    t_ours = per_call_us(lambda: plan_rest_to_rest(DISTANCE, V, A, J), 20_000, args.repeats)
    t_fresh = per_call_us(ruckig_fresh, 20_000, args.repeats)
    t_reuse = per_call_us(lambda: otg.calculate(inp, traj), 20_000, args.repeats)
    print(f"one plan (180°, VC = AC = JC = 1), median of {args.repeats}:")
    print(f"  plan_rest_to_rest        {t_ours:6.2f} µs")
    ratio = t_ours / t_fresh
    print(f"  Ruckig, fresh objects    {t_fresh:6.2f} µs   ours/Ruckig {ratio:.2f} (target ≤ 2)")
    print(f"  Ruckig, reused objects   {t_reuse:6.2f} µs   (the C++ core alone)")

    rng = np.random.default_rng(0)
    n = 1_000_000
    d, v = rng.uniform(-10, 10, n), rng.uniform(0.1, 5, n)
    a, j = rng.uniform(0.1, 5, n), rng.uniform(0.1, 50, n)
    plan_durations(d[:10], v[:10], a[:10], j[:10])  # compile or load the cache
    t = statistics.median(timeit.timeit(lambda: plan_durations(d, v, a, j), number=1)
                          for _ in range(5))
    print(f"batch: {n / t / 1e6:.1f}·10⁶ plans/s ({n} random moves, median of 5)")


if __name__ == "__main__":
    main()
