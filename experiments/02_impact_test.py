"""02 — The paper's impact test (§4.3, Figs. 15–18) in simulation: CSL vs VSL, rigid vs foam.

The arm, under PDESODF with the paper's gains, cruises at the impact speed into a 2.5 kg dummy
head on a 10 N·m/rad neck; a 5 N contact force cuts the motor torque after 1 ms. CSL holds
K_max = 3900 N/m, VSL is scheduled by eq. (88) (K_min at the cruise speed). Prints HIC15, the
first phase's HIC15, peak force and head acceleration over a speed sweep, saves figures like
Figs. 15–18, and optionally fits eqs. (59)–(61) to the simulation (--fit) and shows how the
conclusions move with the assumed contact and rig parameters (--sensitivity).

Run:  python experiments/02_impact_test.py [--out DIR] [--fit] [--sensitivity]
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares

from vsl.contact import CONTACTS
from vsl.impact import ImpactExperiment, ImpactResult, simulate_impacts
from vsl.params import RigParams
from vsl.safety import SafetyModel, hic15_mass_spring_mass, tip_masses

SPEEDS_M_S = (0.1, 0.15, 0.2, 0.25, 0.31, 0.35, 0.4, 0.45, 0.5)
CASES = [(c, m) for c in ("rigid", "foam") for m in ("CSL", "VSL")]


def sweep(params: RigParams, speeds=SPEEDS_M_S, **overrides) -> dict[tuple[str, str], list]:
    exps = [ImpactExperiment(link_mode=m, covering=c, impact_speed_m_s=v, **overrides)
            for c, m in CASES for v in speeds]
    res = simulate_impacts(exps, params)
    n = len(speeds)
    return {case: res[i * n:(i + 1) * n] for i, case in enumerate(CASES)}


def table(results: dict[tuple[str, str], list[ImpactResult]]) -> str:
    head = (f"{'covering':<8}{'link':<5}{'v [m/s]':>8}{'HIC15':>10}{'HIC15 ph.1':>11}"
            f"{'F_max [N]':>10}{'a_max [g]':>10}{'ph.1 [ms]':>10}{'phases':>7}{'cut [ms]':>9}")
    lines = [head, "-" * len(head)]
    for (cov, mode), runs in results.items():
        for r in runs:
            m = r.metrics
            cut = f"{m.torque_cut_s * 1e3:.2f}" if m.torque_cut_s is not None else "—"
            lines.append(
                f"{cov:<8}{mode:<5}{r.experiment.impact_speed_m_s:>8.2f}{m.hic15:>10.2e}"
                f"{m.hic15_first_phase:>11.2e}{m.peak_force_n:>10.2f}{m.peak_head_accel_g:>10.3f}"
                f"{m.first_phase_duration_s * 1e3:>10.2f}{len(m.phases_s):>7}{cut:>9}")
    return "\n".join(lines)


def ratios(results: dict[tuple[str, str], list[ImpactResult]], speed: float = 0.31) -> str:
    lines = []
    for cov in ("rigid", "foam"):
        pick = {mode: next(r for r in results[(cov, mode)]
                           if abs(r.experiment.impact_speed_m_s - speed) < 1e-9)
                for mode in ("CSL", "VSL")}
        c, v = pick["CSL"].metrics, pick["VSL"].metrics
        lines.append(f"{cov:<6} at {speed} m/s: VSL/CSL  HIC15 {v.hic15 / c.hic15:.3f}, "
                     f"first phase {v.hic15_first_phase / c.hic15_first_phase:.3f}, "
                     f"peak force {v.peak_force_n / c.peak_force_n:.3f}")
    return "\n".join(lines)


def figures(results: dict[tuple[str, str], list[ImpactResult]], out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    fig, ax = plt.subplots(2, 2, figsize=(11, 7), sharex="col")
    for col, cov in enumerate(("rigid", "foam")):
        for mode in ("CSL", "VSL"):
            r = next(x for x in results[(cov, mode)] if x.experiment.impact_speed_m_s == 0.31)
            t_ms = r.t * 1e3
            ax[0, col].plot(t_ms, r.contact_force_n, label=mode)
            ax[1, col].plot(t_ms, r.head_accel_g, label=mode)
        ax[0, col].set_title(f"{cov}: VC = 1 rad/s (0.31 m/s)", fontsize=10)
        ax[0, col].set_ylabel("contact force F [N]")
        ax[1, col].set_ylabel("head acceleration [g]")
        ax[1, col].set_xlabel("time from first contact t [ms]")
        ax[0, col].set_xlim(-2, 60 if cov == "foam" else 40)
        for a in ax[:, col]:
            a.grid(alpha=0.3)
            a.legend()
    fig.tight_layout()
    paths.append(out / "fig15_17_impact_time_series.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)

    fig, ax = plt.subplots(1, 2, figsize=(11, 4))
    for (cov, mode), runs in results.items():
        v = [r.experiment.impact_speed_m_s for r in runs]
        style = "-o" if mode == "VSL" else "--s"
        ax[0].plot(v, [r.metrics.hic15 for r in runs], style, label=f"{mode}, {cov}")
        ax[1].plot(v, [r.metrics.peak_force_n for r in runs], style, label=f"{mode}, {cov}")
    ax[0].set_yscale("log")
    ax[0].set_ylabel("HIC15 [-]")
    ax[1].set_ylabel("peak contact force [N]")
    for a in ax:
        a.set_xlabel("impact speed at the tip v [m/s]")
        a.grid(alpha=0.3, which="both")
        a.legend(fontsize=8)
    ax[1].axhline(5.0, color="k", lw=0.8, ls=":")
    fig.tight_layout()
    paths.append(out / "fig16_18_hic_and_force_vs_speed.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)
    return paths


def fit_eq_60(params: RigParams, covering: str, speed: float = 0.5) -> tuple[float, float, float]:
    """Fit K_C and η of eqs. (59)–(61) to simulated first-phase HIC over the stiffness range."""
    ks = np.array([165.5, 300.0, 600.0, 1000.0, 2000.0, 3900.0])
    exps = [ImpactExperiment(link_mode="CSL", covering=covering, impact_speed_m_s=speed,
                             k_min_n_per_m=min(140.0, k), k_max_n_per_m=k) for k in ks]
    sim = np.array([r.metrics.hic15_first_phase for r in simulate_impacts(exps, params)])
    m_end, m_rot = tip_masses(params)

    def model(x: np.ndarray) -> np.ndarray:
        k_c, eta = np.exp(x)
        m_r = m_end + ks / (ks + eta) * m_rot
        return np.array([hic15_mass_spring_mass(k_c, 2.5, float(mr), speed) for mr in m_r])

    fit = least_squares(lambda x: np.log(model(x)) - np.log(sim), x0=[np.log(1e5), np.log(1e3)])
    k_c, eta = np.exp(fit.x)
    return float(k_c), float(eta), float(np.max(np.abs(model(fit.x) / sim - 1)))


def sensitivity(params: RigParams) -> str:
    rows = []

    def line(label: str, p: RigParams = params, **kw: object) -> None:
        res = sweep(p, speeds=(0.31,), **kw)
        cells = []
        for cov in ("rigid", "foam"):
            c, v = res[(cov, "CSL")][0].metrics, res[(cov, "VSL")][0].metrics
            cells.append(f"{c.hic15:.2e} | {v.hic15 / c.hic15:.2f} | "
                         f"{v.peak_force_n / c.peak_force_n:.2f} | {len(c.phases_s)}")
        rows.append(f"| {label} | " + " | ".join(cells) + " |")

    line("defaults")
    for cov in ("rigid", "foam"):
        for f in (0.25, 4.0):
            law = CONTACTS[cov]
            changed = replace(law, stiffness=law.stiffness * f)
            res = simulate_impacts([ImpactExperiment(link_mode=m, covering=cov, contact=changed)
                                    for m in ("CSL", "VSL")], params)
            c, v = res[0].metrics, res[1].metrics
            rows.append(f"| {cov} contact stiffness × {f} | " + (
                f"{c.hic15:.2e} | {v.hic15 / c.hic15:.2f} | {v.peak_force_n / c.peak_force_n:.2f}"
                f" | {len(c.phases_s)} | — | — | — | —" if cov == "rigid" else
                f"— | — | — | — | {c.hic15:.2e} | {v.hic15 / c.hic15:.2f} | "
                f"{v.peak_force_n / c.peak_force_n:.2f} | {len(c.phases_s)}") + " |")
    line("hub inertia × 10 (a geared motor)", replace(params, motor_inertia_kg_m2=0.0227))
    line("detection delay 5 ms", detection_delay_s=0.005)
    line("payload 0.16 kg", replace(params, payload_mass_kg=0.16))
    head = ("| change | rigid CSL HIC15 | rigid VSL/CSL HIC | rigid VSL/CSL F | rigid CSL phases "
            "| foam CSL HIC15 | foam VSL/CSL HIC | foam VSL/CSL F | foam CSL phases |")
    return "\n".join([head, "|---" * 9 + "|", *rows])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "out")
    parser.add_argument("--fit", action="store_true", help="fit K_C and η of eqs. (59)–(61)")
    parser.add_argument("--sensitivity", action="store_true",
                        help="how the conclusions move with contact and rig parameters")
    args = parser.parse_args()
    params = RigParams()
    results = sweep(params)
    print("Impact test (§4.3), PDESODF, 5 N threshold, 1 ms to cut the torque")
    print(table(results))
    print(ratios(results))
    args.out.mkdir(parents=True, exist_ok=True)
    for path in figures(results, args.out):
        print(f"figure: {path}")
    if args.fit:
        m_end, m_rot = tip_masses(params)
        print(f"\nEqs. (59)–(61) fitted to the simulated first phase (M_end = {m_end:.4f} kg, "
              f"M_rot = {m_rot:.4f} kg from the PRBM):")
        for cov in ("rigid", "foam"):
            k_c, eta, err = fit_eq_60(params, cov)
            print(f"  {cov:<6} K_C = {k_c:.4g} N/m, η = {eta:.4g} N/m (max misfit {err:.1%})")
        print("VC from eq. (62) for HIC_max = 0.01 with the rigid K_C, by η "
              "(K_min = 165.5 vs K_max = 3900 N/m):")
        base = SafetyModel()
        for eta in (1e2, 1e3, 1e4, base.eta_n_per_m, 1e6):
            model = replace(base, eta_n_per_m=eta)
            print(f"  η = {eta:8.3g} N/m: VC = {model.velocity_limit_rad_s(0.01, 165.5):.3f} "
                  f"vs {model.velocity_limit_rad_s(0.01, 3900.0):.3f} rad/s")
    if args.sensitivity:
        print("\nSensitivity at 0.31 m/s:")
        print(sensitivity(params))


if __name__ == "__main__":
    main()
