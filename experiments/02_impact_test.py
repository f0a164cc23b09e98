"""02 — The paper's impact test (§4.3, Figs. 15–18) in simulation: CSL vs VSL, rigid vs foam.

The arm, under PDESODF with the paper's gains, cruises at the impact speed into a 2.5 kg dummy
head on a 10 N·m/rad neck; a 5 N contact force cuts the motor torque after 1 ms. CSL holds
K_max = 3900 N/m, VSL is scheduled by eq. (88) (K_min at the cruise speed). Prints HIC15, the
first phase's HIC15, peak force and head acceleration over a speed sweep, saves figures like
Figs. 15–18, and optionally: searches the contact parameters that reproduce the paper's
qualitative findings (--calibrate: the contact laws are a calibration, not a measurement), fits
eqs. (59)–(61) to the simulation with η's profile of misfit (--fit), and shows how the
conclusions move with the assumed contact and rig parameters (--sensitivity).

Run:  python experiments/02_impact_test.py [--out DIR] [--calibrate] [--fit] [--sensitivity]
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from scipy.optimize import brentq

from _impact_calibration import calibrate, findings
from vsl.contact import CONTACTS, ContactLaw, HeadParams
from vsl.impact import ImpactExperiment, ImpactResult, simulate_impacts
from vsl.params import RigParams
from vsl.safety import SafetyModel, hic15_mass_spring_mass, tip_masses

SPEEDS_M_S = (0.1, 0.15, 0.2, 0.25, 0.31, 0.35, 0.4, 0.45, 0.5)
CASES = [(c, m) for c in ("rigid", "foam") for m in ("CSL", "VSL")]


def sweep(params: RigParams, speeds=SPEEDS_M_S, **overrides) -> dict[tuple[str, str], list]:
    exps = [ImpactExperiment(link_mode=m, covering=c, impact_speed_m_s=v, **overrides)
            for c, m in CASES for v in speeds]
    res = simulate_impacts(exps, params=params)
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
            if m.torque_cut_by not in (None, "force_threshold"):
                cut += "*"  # cut by the rig's fallback: the threshold was never reached
            lines.append(
                f"{cov:<8}{mode:<5}{r.experiment.impact_speed_m_s:>8.2f}{m.hic15:>10.2e}"
                f"{m.hic15_first_phase:>11.2e}{m.peak_force_n:>10.2f}{m.peak_head_accel_g:>10.3f}"
                f"{m.first_phase_duration_s * 1e3:>10.2f}{len(m.phases_s):>7}{cut:>9}")
    lines.append("* the torque was cut by the rig's fallback (contact_cut_s after the first "
                 "contact): the contact never reached the force threshold")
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
        ax[0, col].set_xlim(-2, 80 if cov == "foam" else 40)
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


FIT_STIFFNESSES_N_PER_M = (165.5, 300.0, 600.0, 1000.0, 2000.0, 3900.0)
FIT_SPEED_M_S = 0.5
ETA_TOLERANCE = 0.01
"""Largest misfit [-] of eq. (61) to the simulation for which an η counts as fitting: the
simulated HIC itself moves by up to 0.5 % when the plant rate is quadrupled."""


@dataclass(frozen=True)
class FitData:
    """Simulated first-phase HIC15 over the link stiffness range, at one speed."""

    k_link_n_per_m: np.ndarray
    hic15: np.ndarray
    pulse_s: np.ndarray
    """Duration T of each first phase [s]: eq. (59) holds only while the half-sine's best
    window, 0.67023·T (NOTES.md), is ≤ 15 ms."""
    speed_m_s: float


def fit_data(params: RigParams, covering: str, speed: float = FIT_SPEED_M_S) -> FitData:
    ks = np.array(FIT_STIFFNESSES_N_PER_M)
    exps = [ImpactExperiment(link_mode="CSL", covering=covering, impact_speed_m_s=speed,
                             k_min_n_per_m=min(140.0, k), k_max_n_per_m=k) for k in ks]
    res = simulate_impacts(exps, params=params)
    return FitData(ks, np.array([r.metrics.hic15_first_phase for r in res]),
                   np.array([r.metrics.first_phase_duration_s for r in res]), speed)


def fit_k_c(data: FitData, eta: float, m_end: float, m_rot: float) -> tuple[float, float]:
    """For a given η, the K_C of eq. (61) that minimises the largest relative misfit; both.

    HIC ∝ K_C^¾, so scaling K_C scales every prediction alike: the minimax factor is closed.
    """
    m_r = m_end + data.k_link_n_per_m / (data.k_link_n_per_m + eta) * m_rot  # eq. (60)
    ref = np.array([hic15_mass_spring_mass(1e5, 2.5, float(m), data.speed_m_s) for m in m_r])
    ratio = ref / data.hic15
    scale = 2.0 / (ratio.max() + ratio.min())
    misfit = (ratio.max() - ratio.min()) / (ratio.max() + ratio.min())
    return float(1e5 * scale ** (4 / 3)), float(misfit)


def eta_profile(data: FitData, m_end: float, m_rot: float,
                etas: np.ndarray) -> list[tuple[float, float, float]]:
    """(η, K_C, misfit) for each η: the profile of eq. (61)'s misfit over η."""
    return [(float(eta), *fit_k_c(data, float(eta), m_end, m_rot)) for eta in etas]


def allowed_speed_m_s(params: RigParams, hic_max: float, k_min: float) -> float:
    """The impact speed at which the simulated HIC15 (whole record) reaches ``hic_max``, for a
    link whose stiffness at cruise is K_min (VSL by eq. 88; CSL if K_min is the rig's K_max)."""

    def excess(v: float) -> float:
        exp = (ImpactExperiment(link_mode="VSL", impact_speed_m_s=v, k_min_n_per_m=k_min)
               if k_min < 3900.0 else
               ImpactExperiment(link_mode="CSL", impact_speed_m_s=v, k_max_n_per_m=k_min))
        return math.log(simulate_impacts([exp], params=params)[0].metrics.hic15 / hic_max)

    return float(brentq(excess, 0.2, 0.6, xtol=2e-4))


def eq59_validity(data: FitData, k_c: float, neck_n_per_m: float) -> str | None:
    """Why eq. (59) does not describe these impacts, or None if it does."""
    reasons = []
    window = 0.67023 * np.max(data.pulse_s)
    if window > 0.015:
        reasons.append(f"the pulse lasts up to {np.max(data.pulse_s) * 1e3:.0f} ms, so its best "
                       f"HIC window would be {window * 1e3:.0f} ms > 15 ms")
    if neck_n_per_m > 0.1 * k_c:
        reasons.append(f"the neck ({neck_n_per_m:.0f} N/m) is not much softer than the contact "
                       f"(K_C ≈ {k_c:.0f} N/m), while eq. 59 assumes a free head")
    return "; ".join(reasons) or None


def eta_lower_bound(data: FitData, m_end: float, m_rot: float, lo: float, hi: float) -> float:
    """The η between ``lo`` (misfit > tolerance) and ``hi`` (≤) where the misfit crosses it."""
    def gap(log_eta: float) -> float:
        return fit_k_c(data, math.exp(log_eta), m_end, m_rot)[1] - ETA_TOLERANCE

    return math.exp(brentq(gap, math.log(lo), math.log(hi), xtol=1e-3))


def report_fit(params: RigParams, hic_max: float = 0.01) -> str:
    m_end, m_rot = tip_masses(params)
    neck = HeadParams().translational_stiffness_n_per_m
    etas = np.logspace(2, 10, 17)
    out = [f"Eqs. (59)–(61) fitted to the simulated first phase at {FIT_SPEED_M_S} m/s over "
           f"K_L = 165.5–3900 N/m (M_end = {m_end:.4f} kg, M_rot = {m_rot:.4f} kg):"]
    base = SafetyModel()
    lab = base.velocity_limit_rad_s(hic_max, 140.0)
    r = params.total_length_m
    v_sim = {k: allowed_speed_m_s(params, hic_max, k) / r for k in (140.0, 3900.0)}
    for cov in ("rigid", "foam"):
        data = fit_data(params, cov)
        prof = eta_profile(data, m_end, m_rot, etas)
        best = min(prof, key=lambda p: p[2])
        why = eq59_validity(data, best[1], neck)
        if why is not None:
            out.append(f"  {cov}: not shown, eq. 59 is not valid here: {why}")
            continue
        i = next((j for j in range(len(prof)) if all(q[2] <= ETA_TOLERANCE for q in prof[j:])),
                 None)
        if i is None:
            out.append(f"  {cov}: best η = {best[0]:.3g} N/m, K_C = {best[1]:.4g} N/m (misfit "
                       f"{best[2]:.2%}); no range of η fits within {ETA_TOLERANCE:.0%}")
            eta_lo = best[0]
        else:
            eta_lo = (prof[0][0] if i == 0 else
                      eta_lower_bound(data, m_end, m_rot, prof[i - 1][0], prof[i][0]))
            out.append(f"  {cov}: best η = {best[0]:.3g} N/m, K_C = {best[1]:.4g} N/m (misfit "
                       f"{best[2]:.2%}); η is not identifiable, only bounded: every η ≥ "
                       f"{eta_lo:.3g} N/m (up to {etas[-1]:.0e}, the grid's end) fits within "
                       f"{ETA_TOLERANCE:.0%}")
        out.append("\n| η [N/m] | K_C fitted [N/m] | max misfit | VC(K_min 140), this fit "
                   "[rad/s] | VC(K_min 140), SafetyModel K_C, this η [rad/s] |")
        out.append("|---|---|---|---|---|")
        for eta, k_c, mis in prof:
            fitted = replace(base, contact_stiffness_n_per_m=k_c, eta_n_per_m=eta)
            mixed = replace(base, eta_n_per_m=eta)
            out.append(f"| {eta:.3g} | {k_c:.4g} | {mis:.2%}{' ✓' if mis <= ETA_TOLERANCE else ''}"
                       f" | {fitted.velocity_limit_rad_s(hic_max, 140.0):.4f} | "
                       f"{mixed.velocity_limit_rad_s(hic_max, 140.0):.4f} |")
        in_range = [(eta_lo, fit_k_c(data, eta_lo, m_end, m_rot)[0])] + [
            (eta, k_c) for eta, k_c, _ in prof if eta > eta_lo]
        vcs = [replace(base, contact_stiffness_n_per_m=k_c, eta_n_per_m=eta)
               .velocity_limit_rad_s(hic_max, 140.0) for eta, k_c in in_range]
        ours = [replace(base, eta_n_per_m=eta).velocity_limit_rad_s(hic_max, 140.0)
                for eta, _ in in_range]
        out.append(f"Over η ≥ {eta_lo:.3g} N/m, VC(K_min 140) = {min(vcs):.4f}–{max(vcs):.4f} "
                   f"rad/s with each η's K_C, {min(ours):.4f}–{max(ours):.4f} rad/s with "
                   "SafetyModel's K_C.")
    out.append(f"\nThe lab's limit: SafetyModel().velocity_limit_rad_s({hic_max}, 140) = "
               f"{lab:.4f} rad/s (K_C = {base.contact_stiffness_n_per_m:.4g} N/m, "
               f"η = {base.eta_n_per_m:.3g} N/m).")
    for k, vc in v_sim.items():
        limit = base.velocity_limit_rad_s(hic_max, k)
        out.append(f"Simulated impacts reach HIC15 = {hic_max} at VC = {vc:.4f} rad/s with "
                   f"K_min = {k:g} N/m; eq. (62) with SafetyModel gives {limit:.4f} rad/s "
                   f"({'safe' if limit <= vc else 'UNSAFE'}; the supervisor's trip at +5 %, "
                   f"{limit * 1.05:.4f} rad/s, is {'below' if limit * 1.05 <= vc else 'ABOVE'}"
                   " it).")
    return "\n".join(out)


def _sensitivity_cells(res: list[ImpactResult], cov: str) -> str:
    f = findings(res[0], res[1])
    cells = f"{res[0].metrics.hic15:.2e} | {f.hic_ratio:.2f} | {f.force_ratio:.2f} | {f.csl_phases}"
    if cov == "rigid":
        cells += f" | {f.second_start_ms:.1f}" if f.csl_phases > 1 else " | —"
    return cells


def sensitivity(params: RigParams) -> str:
    """The findings at 0.31 m/s when one assumption changes (— : that covering is unchanged)."""
    rows = []
    blank = {"rigid": "— | — | — | — | —", "foam": "— | — | — | —"}

    def run(p: RigParams, cov: str, law: ContactLaw | None = None,
            **kw: float) -> list[ImpactResult]:
        return simulate_impacts([ImpactExperiment(link_mode=m, covering=cov, contact=law,
                                                  **kw)  # type: ignore[arg-type]
                                 for m in ("CSL", "VSL")], params=p)

    def line(label: str, p: RigParams = params, **kw: float) -> None:
        rows.append(f"| {label} | " + " | ".join(_sensitivity_cells(run(p, cov, **kw), cov)
                                                 for cov in ("rigid", "foam")) + " |")

    def law_line(label: str, cov: str, law: ContactLaw) -> None:
        cells = {c: blank[c] for c in ("rigid", "foam")}
        cells[cov] = _sensitivity_cells(run(params, cov, law), cov)
        rows.append(f"| {label} | {cells['rigid']} | {cells['foam']} |")

    line("defaults")
    for cov, es in (("rigid", (0.4, 0.5, 0.55, 0.6, 0.7)), ("foam", (0.1, 0.2, 0.3, 0.4))):
        law = CONTACTS[cov]
        for f in (0.25, 4.0):
            law_line(f"{cov} contact stiffness × {f}", cov,
                     replace(law, stiffness=law.stiffness * f))
        for e in es:
            law_line(f"{cov} restitution {law.restitution:g} → {e:g}", cov,
                     replace(law, restitution=e))
    line("hub inertia × 10 (a geared motor)", replace(params, motor_inertia_kg_m2=0.0227))
    line("detection delay 5 ms", detection_delay_s=0.005)
    line("payload 0.16 kg", replace(params, payload_mass_kg=0.16))
    head = ("| change | rigid CSL HIC15 | rigid VSL/CSL HIC | rigid VSL/CSL F | rigid CSL phases "
            "| rigid CSL 2nd at [ms] | foam CSL HIC15 | foam VSL/CSL HIC | foam VSL/CSL F "
            "| foam CSL phases |")
    return "\n".join([head, "|---" * 10 + "|", *rows])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "out")
    parser.add_argument("--calibrate", action="store_true",
                        help="search the contact laws that reproduce the paper's findings")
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
    if args.calibrate:
        print("\nCalibration of the contact laws to §4.3's findings at 0.31 m/s:")
        print(calibrate(params))
    if args.fit:
        print()
        print(report_fit(params))
    if args.sensitivity:
        print("\nSensitivity at 0.31 m/s:")
        print(sensitivity(params))


if __name__ == "__main__":
    main()
