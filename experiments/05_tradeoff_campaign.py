"""05 — The safety–performance trade-off, mapped by the lab itself (issue 24).

The paper's point (§4): a soft link is safe at impact (low HIC), a stiff one moves precisely
(low tip deflection ψ), and the VSL schedule (eq. 88) aims to get both. This script starts a
lab (simulated rig, a SQLite file under DIR) and runs the trade-off as two campaigns of the
paper's motion test at VC = 0.9 rad/s, each trial also striking the foam-covered head at its
cruise tip speed (a paired impact):

- CSL: the constant stiffness K varied in [140, 3800] N/m (log);
- VSL: eq. (88) from K_max = 3900 N/m at rest to the K_min it cruises at, K_min varied likewise;

both minimising ψ (``tip_deflection_rms_mm``) and the paired impact's HIC15. Every proposal
passes the interlock and runs as an ordinary queue item (``campaign = N`` on the Runs page).
It prints both Pareto fronts and, for each CSL trial where the links differ (K < 1500 N/m), the
least ψ of the VSL trials whose HIC15 is at most that trial's (an equal HIC bound), and writes
``tradeoff_pareto.png`` to DIR.

    python experiments/05_tradeoff_campaign.py [--out DIR] [--trials N]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path
from typing import Any

from vsl_lab.lab import Lab
from vsl_lab.services.campaigns import store, views
from vsl_lab.services.campaigns.spec import CampaignSpec
from vsl_lab.settings import Settings

V_MAX_RAD_S = 0.9
DIFFERENT_BELOW_N_PER_M = 1500.0
FIELDS = {"CSL": "k_constant_n_per_m", "VSL": "k_min_n_per_m"}


def campaign(link: str, n_trials: int) -> CampaignSpec:
    return CampaignSpec.model_validate({
        "name": f"{link}: psi vs HIC15", "n_trials": n_trials, "parallel": 3, "seed": 0,
        "base": {"kind": "motion", "stiffness_mode": "constant" if link == "CSL" else
                 "scheduled", "v_max_rad_s": V_MAX_RAD_S, "settle_s": 0.2,
                 "store_series": False},
        "paired_impact": {"kind": "impact", "covering": "foam", "store_series": False},
        "space": [{"field": FIELDS[link], "low": 140.0, "high": 3800.0, "log": True}],
        "objectives": [{"metric": "tip_deflection_rms_mm"},
                       {"metric": "hic15", "of": "paired"}]})


def run_campaigns(db_dir: Path, n_trials: int) -> dict[str, dict[str, Any]]:
    """Both campaigns on one lab, to the end; their views (``GET /campaigns/{id}``)."""
    lab = Lab(Settings(database_url=f"sqlite:///{db_dir / 'lab.sqlite3'}",
                       viewer_enabled=False, log_level="warning"))
    lab.start()
    try:
        ids = {link: store.create(lab.factory, lab.bus, campaign(link, n_trials), "05")
               for link in FIELDS}
        while True:
            with lab.factory() as session:
                out = {link: views.view(session, i) for link, i in ids.items()}
            if all(v["state"] != "running" for v in out.values()):
                return out
            time.sleep(0.5)
    finally:
        lab.stop()


def front(view: dict[str, Any]) -> list[dict[str, Any]]:
    return sorted((t for t in view["trials"] if t["number"] in view["best"]),
                  key=lambda t: t["values"][1])


def report(views_: dict[str, dict[str, Any]]) -> str:
    lines = []
    for link, view in views_.items():
        lines.append(f"{link}: {view['counts']['complete']} trials complete of "
                     f"{view['n_trials']} (campaign {view['id']}); Pareto front:")
        lines.append(f"  {FIELDS[link]:>20s} {'ψ [mm]':>9s} {'HIC15':>11s}  runs")
        for t in front(view):
            lines.append(f"  {t['params'][FIELDS[link]]:20.1f} {t['values'][0]:9.4f} "
                         f"{t['values'][1]:11.4e}  {t['run_ids']}")
    vsl = [(t["values"][1], t["values"][0]) for t in views_["VSL"]["trials"] if t["feasible"]]
    lines.append(f"At an equal HIC15 bound, each CSL trial (K < {DIFFERENT_BELOW_N_PER_M:g} "
                 "N/m) against the least ψ of the VSL trials within its HIC15:")
    lines.append(f"  {'K [N/m]':>9s} {'HIC15':>11s} {'ψ CSL':>8s} {'ψ VSL':>8s}  VSL/CSL")
    wins = compared = 0
    for t in sorted(views_["CSL"]["trials"], key=lambda t: t["params"][FIELDS["CSL"]]):
        k = t["params"][FIELDS["CSL"]]
        if k >= DIFFERENT_BELOW_N_PER_M or not t["values"]:
            continue
        within = [psi for hic, psi in vsl if hic <= t["values"][1]]
        if not within:  # no VSL trial as soft: not comparable at this bound
            continue
        v = min(within)
        compared += 1
        wins += v < t["values"][0]
        lines.append(f"  {k:9.1f} {t['values'][1]:11.4e} {t['values'][0]:8.4f} {v:8.4f}  "
                     f"{v / t['values'][0]:.3f}")
    lines.append(f"VSL has less deflection at equal HIC15 in {wins} of {compared} CSL trials")
    return "\n".join(lines)


def figure(views_: dict[str, dict[str, Any]], path: Path) -> None:
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    for (link, view), color in zip(views_.items(), ("#1f77b4", "#d62728"), strict=True):
        done = [t for t in view["trials"] if t["values"]]
        ax.scatter([t["values"][1] for t in done], [t["values"][0] for t in done], s=18,
                   color=color, alpha=0.35, label=f"{link} trials")
        f = front(view)
        ax.plot([t["values"][1] for t in f], [t["values"][0] for t in f], "-o", color=color,
                ms=4, label=f"{link} Pareto front")
    ax.set_xlabel("HIC15 of the paired impact (foam) [-]")
    ax.set_ylabel("tip deflection ψ (RMS) [mm]")
    ax.set_yscale("log")
    ax.set_title(f"Safety–performance trade-off at VC = {V_MAX_RAD_S} rad/s (lab campaigns)")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=Path(__file__).parent / "out")
    p.add_argument("--trials", type=int, default=16, help="trials per campaign (default 16)")
    args = p.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as db_dir:
        result = run_campaigns(Path(db_dir), args.trials)
    print(report(result))
    figure(result, args.out / "tradeoff_pareto.png")
    print(f"wrote {args.out / 'tradeoff_pareto.png'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
