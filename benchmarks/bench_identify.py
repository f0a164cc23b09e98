"""Benchmark of one identification: five excitation runs of a few seconds, fitted on one core.

The runs are simulated on a rig with hidden parameters (payload +25 %, damping ×2, friction
+50 %) and recorded through noisy sensors (``vsl.sensors``); ``vsl.identify.identify`` fits the
default four parameters from the nominal model. Prints the median wall time of the fit (target:
under a minute on one core), the simulations it needed, the time per simulation of the five
runs, and the estimates' errors against the truth in units of their standard errors.

Run:  python benchmarks/bench_identify.py [--repeats N]
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from dataclasses import replace

os.environ.setdefault("NUMBA_NUM_THREADS", "1")  # one core, as the target says

from vsl.excitation import Excitation
from vsl.identify import identify
from vsl.params import RigParams
from vsl.sensors import measure
from vsl.sim import Imperfections, MotionExperiment, simulate_motion

NOMINAL, IMP = RigParams(), Imperfections()
TRUTH_P = replace(NOMINAL, payload_mass_kg=0.1, link_damping_nms_per_rad=0.0152)
TRUTH_I = replace(IMP, coulomb_friction_nm=0.03, viscous_friction_nms_per_rad=0.015)


def runs() -> list:
    out = []
    for i, k in enumerate((300.0, 600.0, 1200.0, 2400.0, 3900.0)):
        exp = MotionExperiment(
            controller="PD", excitation=Excitation(stiffness_levels_n_per_m=(k,),
                                                   multisine_s=2.0, rest_s=0.3),
            v_max_rad_s=0.7, a_max_rad_s2=20.0, j_max_rad_s3=400.0, settle_s=0.3,
            imperfections=TRUTH_I, seed=i)
        out.append(measure(simulate_motion(exp, TRUTH_P, controller_params=NOMINAL), seed=i))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    recorded = runs()
    seconds = sum(r.data.shape[0] for r in recorded) / 2000.0
    print(f"5 runs, {seconds:.1f} s of samples at 2 kHz "
          f"({', '.join(f'{r.data.shape[0] / 2000:.1f}' for r in recorded)} s)")
    identify(recorded[:1], fit=("coulomb_friction_nm",), max_evaluations=3)  # compile
    times, res = [], None
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        res = identify(recorded, params=NOMINAL, imperfections=IMP)
        times.append(time.perf_counter() - t0)
    assert res is not None
    median = statistics.median(times)
    print(f"identification: median {median:.2f} s over {args.repeats} "
          f"(min {min(times):.2f}, max {max(times):.2f}); target < 60 s on one core "
          f"→ {60 / median:.0f}× inside it")
    print(f"simulations of the five runs: {res.evaluations}; "
          f"{1e3 * median / res.evaluations:.1f} ms each")
    truth = {"payload_mass_kg": TRUTH_P.payload_mass_kg,
             "link_damping_nms_per_rad": TRUTH_P.link_damping_nms_per_rad,
             "coulomb_friction_nm": TRUTH_I.coulomb_friction_nm,
             "viscous_friction_nms_per_rad": TRUTH_I.viscous_friction_nms_per_rad}
    for name, value in truth.items():
        est, se = res.estimates[name], res.stderr[name]
        print(f"  {name:30s} truth {value:.5g}  estimate {est:.5g} ± {se:.2g}  "
              f"error {100 * (est / value - 1):+.3f} % = {(est - value) / se:+.2f} σ")


if __name__ == "__main__":
    main()
