"""Benchmark of identification: five excitation runs of 6.5 s, fitted on one core, for each
controller (PD, PDESO, PDESODF) and each method (closed loop, output error).

The runs are simulated on a rig with hidden parameters (issue 23: payload −20 %, link damping
×0.7, Coulomb friction ×2) and recorded through noisy sensors (``vsl.sensors``);
``vsl.identify.identify`` fits the default four parameters from the nominal model. Prints, per
controller and method, the median wall time of ``--repeat`` fits (target: a PDESODF
output-error fit under 30 s) and their median CPU time (what the wall time is on a quiet
machine: other processes on a shared one stretch the wall time, not the CPU time), each
estimate's error against the truth, and each channel's residual ÷ its noise.

Run:  python benchmarks/bench_identify.py [--controllers PD PDESODF] [--methods output_error]
      [--repeat 3]
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from dataclasses import replace

os.environ.setdefault("NUMBA_NUM_THREADS", "1")  # one core, as the target says

from vsl.excitation import Excitation
from vsl.identification import sensor_noise
from vsl.identify import identify
from vsl.params import RigParams
from vsl.sensors import SensorNoise, measure
from vsl.sim import Imperfections, MotionExperiment, MotionResult, simulate_motion

NOMINAL, IMP = RigParams(), Imperfections()
TRUTH_P = replace(NOMINAL, payload_mass_kg=0.8 * NOMINAL.payload_mass_kg,
                  link_damping_nms_per_rad=0.7 * NOMINAL.link_damping_nms_per_rad)
TRUTH_I = replace(IMP, coulomb_friction_nm=2.0 * IMP.coulomb_friction_nm)
TRUTH = {"payload_mass_kg": TRUTH_P.payload_mass_kg,
         "link_damping_nms_per_rad": TRUTH_P.link_damping_nms_per_rad,
         "coulomb_friction_nm": TRUTH_I.coulomb_friction_nm,
         "viscous_friction_nms_per_rad": TRUTH_I.viscous_friction_nms_per_rad}


def runs(controller: str) -> list[MotionResult]:
    out = []
    for i, k in enumerate((300.0, 600.0, 1200.0, 2400.0, 3900.0)):
        exp = MotionExperiment(
            controller=controller,  # type: ignore[arg-type]
            excitation=Excitation(stiffness_levels_n_per_m=(k,), multisine_s=2.0, rest_s=0.3),
            v_max_rad_s=0.7, a_max_rad_s2=20.0, j_max_rad_s3=400.0, settle_s=0.3,
            imperfections=TRUTH_I, seed=i)
        out.append(measure(simulate_motion(exp, TRUTH_P, controller_params=NOMINAL), seed=i))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--controllers", nargs="+", default=["PD", "PDESO", "PDESODF"])
    ap.add_argument("--methods", nargs="+", default=["closed_loop", "output_error"])
    ap.add_argument("--repeat", type=int, default=1, help="fits per controller and method "
                    "(the times printed are their medians)")
    args = ap.parse_args()
    for method in args.methods:  # compile
        identify(runs("PD")[:1], fit=("coulomb_friction_nm",), max_evaluations=2,
                 method=method)
    print(f"{'controller':10s} {'method':13s} {'wall [s]':>8s} {'cpu [s]':>7s} "
          + " ".join(f"{n[:14]:>14s}" for n in TRUTH) + "   residual/noise per channel")
    for controller in args.controllers:
        recorded = runs(controller)
        for method in args.methods:
            walls, cpus = [], []
            for _ in range(max(1, args.repeat)):
                t0, c0 = time.perf_counter(), time.process_time()
                res = identify(recorded, params=NOMINAL, imperfections=IMP, method=method)
                walls.append(time.perf_counter() - t0)
                cpus.append(time.process_time() - c0)
            seconds, cpu = statistics.median(walls), statistics.median(cpus)
            errors = " ".join(f"{100 * (res.estimates[n] / v - 1):+13.2f}%"
                              if n in res.estimates else f"{'n/a':>14s}"
                              for n, v in TRUTH.items())
            stated = sensor_noise(res.channels, SensorNoise(), [
                (r.experiment.imperfections.strain_gauge_noise_m, r.data.shape[0])
                for r in recorded])
            ratios = ", ".join(f"{c} {res.residual_rms[c] / stated[c]:.2f}"
                               for c in res.channels if stated[c] > 0)
            print(f"{controller:10s} {method:13s} {seconds:8.1f} {cpu:7.1f} {errors}   {ratios}",
                  flush=True)
    print("residual/noise: RMS(measured − model) ÷ the sensor's stated noise (the encoder's "
          "step/√12, 1 mrad/s, 1 mN·m, the gauges' 5 µm), "
          "nothing else (the verdict's σ also allows for what the encoder's steps did through "
          "the closed loop)")


if __name__ == "__main__":
    main()
