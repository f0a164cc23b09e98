"""Calibrating the digital twin against a rig whose parameters are hidden (beyond the paper).

A "real" rig is played by the simulator with hidden parameters (payload +25 %, link damping ×2,
Coulomb and viscous friction +50 %) and noisy sensors (``vsl.sensors``): the script only uses
what its sensors record, as the lab does with ``vsl-lab rig-emulator --truth``. It

1. runs five excitation experiments on it (``vsl.excitation``) and identifies the four
   parameters from the nominal model (``vsl.identify``), with standard errors;
2. predicts a fresh motion test (the paper's, PDESODF) with the nominal twin and with the
   calibrated one, against what the rig records: tracking error and tip deflection over time;
3. shows how the HIC-derived velocity limit (eq. 62) and the safety interlock's decisions
   change once the calibration is active.

Run:  python experiments/03_calibration.py [--out DIR]
"""

from __future__ import annotations

import argparse
import math
from dataclasses import replace
from pathlib import Path

import numpy as np

from vsl.excitation import Excitation
from vsl.identify import identify
from vsl.params import RigParams
from vsl.safety import SafetyModel
from vsl.sensors import measure
from vsl.sim import CHANNELS, Imperfections, MotionExperiment, MotionResult, simulate_motion
from vsl.stepper import peak_speeds
from vsl.stiffness import link_stiffness_from_pressure
from vsl.twin import RigModel
from vsl_lab.errors import Invalid
from vsl_lab.rig.base import RigLimits
from vsl_lab.services.validation import NOMINAL as NOMINAL_MODEL
from vsl_lab.services.validation import ActiveModel, check_spec
from vsl_lab.specs import MotionSpec

NOMINAL, IMP = RigParams(), Imperfections()
TRUTH = RigModel(replace(NOMINAL, payload_mass_kg=0.10, link_damping_nms_per_rad=0.0152),
                 {"coulomb_friction_nm": 0.03, "viscous_friction_nms_per_rad": 0.015})
"""The hidden rig (the script's oracle; identification never reads it)."""
HIC_MAX = 0.01


def on_rig(exp: MotionExperiment, seed: int) -> MotionResult:
    """What the hidden rig records of ``exp`` (its controller built on the nominal model)."""
    return measure(simulate_motion(TRUTH.apply(exp), TRUTH.params, controller_params=NOMINAL),
                   seed=seed)


def twin(exp: MotionExperiment, model: RigModel | None) -> MotionResult:
    """The twin's prediction of ``exp``: the nominal rig, or a calibrated model's plant."""
    if model is None:
        return simulate_motion(exp, NOMINAL)
    return simulate_motion(model.apply(exp), model.params, controller_params=NOMINAL)


def column(r: MotionResult, name: str) -> np.ndarray:
    return np.asarray(r.data[:, CHANNELS.index(name)], dtype=np.float64)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path(__file__).parent / "out")
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)

    # 1. excite and identify ----------------------------------------------------------------
    runs = [on_rig(MotionExperiment(
        controller="PD", excitation=Excitation(stiffness_levels_n_per_m=(k,), multisine_s=2.0,
                                               rest_s=0.3),
        v_max_rad_s=0.7, a_max_rad_s2=20.0, j_max_rad_s3=400.0, settle_s=0.3, seed=i), seed=i)
        for i, k in enumerate((300.0, 600.0, 1200.0, 2400.0, 3900.0))]
    res = identify(runs, params=NOMINAL, imperfections=IMP)
    model = res.model()
    truth = {**{k: getattr(TRUTH.params, k) for k in ("payload_mass_kg",
                                                      "link_damping_nms_per_rad")},
             **TRUTH.imperfections}
    print("1. Identification from 5 excitation runs "
          f"({sum(r.data.shape[0] for r in runs) / 2000:.1f} s of samples)")
    print(f"{'parameter':32s} {'nominal':>10s} {'truth':>10s} {'estimate':>10s} {'± stderr':>9s}"
          f" {'error':>8s} {'error/σ':>8s}")
    for name in res.fit:
        est, se, value = res.estimates[name], res.stderr[name], truth[name]
        print(f"{name:32s} {res.initial[name]:10.5g} {value:10.5g} {est:10.5g} {se:9.2g} "
              f"{100 * (est / value - 1):+7.3f}% {(est - value) / se:+8.2f}")
    print("residual RMS per channel, nominal → calibrated: " + "; ".join(
        f"{c} {res.initial_residual_rms[c]:.3g} → {res.residual_rms[c]:.3g}"
        for c in res.channels))

    # 2. predict a fresh motion test -------------------------------------------------------
    exp = MotionExperiment(seed=99)  # the paper's motion test, PDESODF
    measured = on_rig(exp, seed=99)
    before, after = twin(exp, None), twin(exp, model)
    e_meas = column(measured, "q1_rad") - column(measured, "q1_ref_rad")
    print("\n2. A fresh motion test (§4.2, PDESODF) predicted by the twin, against the rig")
    print(f"{'':24s} {'max |e| [mrad]':>15s} {'ψ [mm]':>8s} {'RMS Δe [mrad]':>14s} "
          f"{'RMS Δδ_t [mm]':>14s}")
    rows = {}
    for label, r in (("rig (measured)", measured), ("twin, nominal", before),
                     ("twin, calibrated", after)):
        e = column(r, "q1_rad") - column(r, "q1_ref_rad")
        tip = column(r, "tip_deflection_m")
        de = math.sqrt(float(np.mean((e - e_meas) ** 2)))
        dtip = math.sqrt(float(np.mean((tip - column(measured, "tip_deflection_m")) ** 2)))
        rows[label] = (de, dtip)
        print(f"{label:24s} {1e3 * float(np.max(np.abs(e))):15.3f} "
              f"{1e3 * math.sqrt(float(np.mean(tip ** 2))):8.4f} {1e3 * de:14.4f} "
              f"{1e3 * dtip:14.5f}")
    print(f"prediction error of the tracking error: {rows['twin, nominal'][0] * 1e3:.4f} → "
          f"{rows['twin, calibrated'][0] * 1e3:.4f} mrad RMS "
          f"({rows['twin, nominal'][0] / rows['twin, calibrated'][0]:.0f}× smaller); of the "
          f"tip deflection {rows['twin, nominal'][1] * 1e3:.5f} → "
          f"{rows['twin, calibrated'][1] * 1e3:.5f} mm RMS, of which the strain gauges' "
          f"own noise is {exp.imperfections.strain_gauge_noise_m * 1e3:.5f} mm")

    # 3. the velocity limit and the interlock -----------------------------------------------
    k0 = float(link_stiffness_from_pressure(0.0))
    limits = {"nominal": SafetyModel().velocity_limit_rad_s(HIC_MAX, k0),
              "calibrated": SafetyModel.for_rig(model.params).velocity_limit_rad_s(HIC_MAX, k0),
              "truth": SafetyModel.for_rig(TRUTH.params).velocity_limit_rad_s(HIC_MAX, k0)}
    print("\n3. Eq. (62) at K_L(0 Pa) = {:.1f} N/m, HIC_max = {:g}: VC = {}".format(
        k0, HIC_MAX, ", ".join(f"{k} {v:.4f} rad/s" for k, v in limits.items())))
    active = ActiveModel(1, model)
    print(f"{'v_max [rad/s]':>13s} {'nominal interlock':>18s} {'calibrated':>11s} "
          f"{'rig peak [rad/s]':>17s} {'within the true limit':>22s}")
    for v in (0.95, 0.98, 1.00, 1.03):
        spec = MotionSpec(v_max_rad_s=v)
        decisions = []
        for m in (NOMINAL_MODEL, active):
            try:
                check_spec(spec, RigLimits(), HIC_MAX, model=m)
                decisions.append("accepts")
            except Invalid:
                decisions.append("refuses")
        peak = peak_speeds(TRUTH.apply(replace(exp, v_max_rad_s=v)), TRUTH.params,
                           controller_params=NOMINAL).max_rad_s
        print(f"{v:13.2f} {decisions[0]:>18s} {decisions[1]:>11s} {peak:17.4f} "
              f"{'yes' if peak <= limits['truth'] else 'NO':>22s}")

    try:
        import matplotlib.pyplot as plt
    except ImportError:
        return
    fig, axes = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    t = measured.t
    for label, r, style in (("rig (measured)", measured, "k-"),
                            ("twin, nominal", before, "C1--"),
                            ("twin, calibrated", after, "C0:")):
        axes[0].plot(t, 1e3 * (column(r, "q1_rad") - column(r, "q1_ref_rad")), style,
                     label=label, lw=1)
        axes[1].plot(t, 1e3 * column(r, "tip_deflection_m"), style, label=label, lw=1)
    axes[0].set_ylabel("tracking error q1 − q_d [mrad]")
    axes[1].set_ylabel("tip deflection δ_t [mm]")
    axes[1].set_xlabel("time [s]")
    axes[0].legend()
    axes[0].set_title("Motion test on a rig with hidden parameters: the twin before and after "
                      "calibration")
    fig.tight_layout()
    fig.savefig(args.out / "calibration_prediction.png", dpi=120)
    print(f"\nfigure: {args.out / 'calibration_prediction.png'}")


if __name__ == "__main__":
    main()
