"""01 — The paper's motion test (§4.2, Fig. 14) in simulation, with PD, PDESO and PDESODF.

q_d = 180°, VC = AC = JC = 1, stiffness scheduled by eq. (88) from 3900 N/m at rest to 140 N/m at
VC, K_P = 25, K_D = 10, L = [3000, 3e6, 2e9], α1 = 0.5, α2 = 8, 2 kHz, with friction, a model
mismatch and sensor noise (``vsl.sim.Imperfections``). Prints the table of tracking error and
tip-deflection RMS ψ (eq. 89), medians over seeds, and saves a figure like Fig. 14.

Run:  python experiments/01_motion_test.py [--out DIR] [--seeds N] [--sensitivity]

``--sensitivity`` also prints, as a Markdown table, how each imperfection alone moves the
tracking error and ψ.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import replace
from pathlib import Path

import numpy as np

from vsl import ControllerGains, Imperfections, MotionExperiment, MotionResult, simulate_many

CASES: dict[str, MotionExperiment] = {
    "PD": MotionExperiment(controller="PD"),
    "PDESO": MotionExperiment(controller="PDESO"),
    "PDESODF": MotionExperiment(controller="PDESODF"),
    "PDESODF (eq. 52 as printed)": MotionExperiment(
        controller="PDESODF", gains=ControllerGains(slow_manifold="paper")
    ),
}
PAPER_PSI_MM = {"PDESO": 0.45, "PDESODF": 0.41}


def run(seeds: int) -> dict[str, list[MotionResult]]:
    exps = [replace(e, seed=s) for e in CASES.values() for s in range(seeds)]
    results = simulate_many(exps)
    return {name: results[i * seeds:(i + 1) * seeds] for i, name in enumerate(CASES)}


def table(results: dict[str, list[MotionResult]]) -> str:
    head = (f"{'controller':<29}{'max |e| [deg]':>14}{'rms e [deg]':>12}{'final e [deg]':>14}"
            f"{'ψ [mm]':>9}{'paper ψ':>9}{'peak q̇ [rad/s]':>16}{'peak τ [N·m]':>13}")
    lines = [head, "-" * len(head)]
    for name, runs in results.items():
        med = {f: float(np.median([getattr(r.metrics, f) for r in runs]))
               for f in ("tracking_error_max_rad", "tracking_error_rms_rad", "final_error_rad",
                         "tip_deflection_rms_mm", "peak_speed_rad_s", "peak_torque_nm")}
        paper = PAPER_PSI_MM.get(name)
        lines.append(
            f"{name:<29}{math.degrees(med['tracking_error_max_rad']):>14.3f}"
            f"{math.degrees(med['tracking_error_rms_rad']):>12.3f}"
            f"{math.degrees(med['final_error_rad']):>14.4f}"
            f"{med['tip_deflection_rms_mm']:>9.4f}{paper if paper else '—':>9}"
            f"{med['peak_speed_rad_s']:>16.3f}{med['peak_torque_nm']:>13.3f}"
        )
    return "\n".join(lines)


def figure(results: dict[str, list[MotionResult]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(4, 1, figsize=(8, 11), sharex=True)
    ref = results["PDESO"][0]
    ax[0].plot(ref.t, np.degrees(ref.q1_ref_rad), "k--", label="reference q_d")
    for name in ("PD", "PDESO", "PDESODF"):
        r = results[name][0]
        ax[0].plot(r.t, np.degrees(r.q1_rad), label=name)
        ax[1].plot(r.t, r.q1_dot_rad_s, label=name)
        if name != "PD":  # as in the paper, PD's vibration is not shown: it does not track
            ax[2].plot(r.t, np.asarray(r.tip_deflection_m) * 1e3,
                       label=f"{name} (ψ = {r.metrics.tip_deflection_rms_mm:.3f} mm)")
        ax[3].plot(r.t, r.torque_nm, label=name)
    ax[1].axhline(ref.experiment.v_max_rad_s, color="r", ls=":", label="VC")
    twin = ax[1].twinx()
    twin.plot(ref.t, ref.k_link_n_per_m, color="0.6", lw=0.8)
    twin.set_ylabel("link stiffness K_L [N/m]", color="0.4")
    ax[0].set_ylabel("hub angle q1 [deg]")
    ax[1].set_ylabel("hub velocity q̇1 [rad/s]")
    ax[2].set_ylabel("tip deflection δ_t [mm]")
    ax[3].set_ylabel("motor torque τ [N·m]")
    ax[3].set_xlabel("time t [s]")
    titles = ("(a) hub angle", "(b) velocity and stiffness", "(c) tip deflection", "(d) torque")
    for a, title in zip(ax, titles, strict=True):
        a.set_title(title, loc="left", fontsize=9)
        a.grid(alpha=0.3)
        a.legend(fontsize=8, loc="upper right")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def sensitivity(seeds: int) -> str:
    d = Imperfections()
    plants = {
        "all imperfections (default)": d,
        "no friction": replace(d, coulomb_friction_nm=0.0, viscous_friction_nms_per_rad=0.0),
        "exact nominal model": replace(d, nominal_payload_scale=1.0, nominal_inertia_scale=1.0),
        "no strain-gauge noise": replace(d, strain_gauge_noise_m=0.0),
        "20 µm gauge noise": replace(d, strain_gauge_noise_m=20e-6),
        "14-bit encoder": replace(d, encoder_counts_per_rev=2**14),
        "0.2 s pressure lag": replace(d, pressure_lag_s=0.2),
        "ideal plant": Imperfections.none(),
    }
    kinds = ("PD", "PDESO", "PDESODF")
    exps = [MotionExperiment(controller=c, imperfections=imp, seed=s)
            for imp in plants.values() for c in kinds for s in range(seeds)]
    res = simulate_many(exps)
    lines = ["| plant | " + " | ".join(f"{c} e [°] | {c} ψ [mm]" for c in kinds) + " |",
             "|---" * (1 + 2 * len(kinds)) + "|"]
    for i, name in enumerate(plants):
        cells = []
        for j in range(len(kinds)):
            runs = res[(i * len(kinds) + j) * seeds:(i * len(kinds) + j + 1) * seeds]
            e = np.median([r.metrics.tracking_error_max_rad for r in runs])
            psi = np.median([r.metrics.tip_deflection_rms_mm for r in runs])
            cells.append(f"{math.degrees(e):.3g} | {psi:.3f}")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "out")
    parser.add_argument("--seeds", type=int, default=5, help="noise seeds per controller")
    parser.add_argument("--sensitivity", action="store_true",
                        help="also print the one-imperfection-at-a-time table")
    args = parser.parse_args()
    if args.seeds < 1:
        parser.error("--seeds must be ≥ 1")
    results = run(args.seeds)
    print("Motion test (§4.2): q_d = 180°, VC = AC = JC = 1, scheduled stiffness, 2 kHz;"
          f" medians over {args.seeds} seeds")
    print(table(results))
    fig_path = args.out / "fig14_motion_test.png"
    figure(results, fig_path)
    print(f"figure: {fig_path}")
    if args.sensitivity:
        print(f"\nSensitivity (medians over {args.seeds} seeds; e = max tracking error):")
        print(sensitivity(args.seeds))


if __name__ == "__main__":
    main()
