"""04 — When does the rigid impact's second contact come? (§4.3; issue 23, item 5)

The paper reports, for the rigid impact at 0.31 m/s, a second contact ≈ 10 ms after the first
for both CSL and VSL. With the defaults the model gives ≈ 9 ms for CSL but ≈ 56 ms for VSL. This
script varies, one at a time, each value the paper states or implies for that impact — the
payload mass, the link stiffness at the impact (through K_min, and through the response time
of the pressure regulator, which decides how far the link has softened when the head is met),
and the contact law's stiffness and restitution — and prints when the second contact starts.

    python experiments/04_second_contact.py [--out DIR]

It writes ``second_contact.md`` (the tables quoted in ``docs/paper-reproduction.md``) to DIR.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import replace
from pathlib import Path

from vsl.contact import CONTACTS
from vsl.impact import ImpactExperiment, simulate_impact
from vsl.params import RigParams
from vsl.sim import Imperfections

SPEED_M_S = 0.31


def second_contact_ms(link_mode: str, params: RigParams | None = None,
                      **changes: object) -> tuple[float, float]:
    """(start of the second contact phase after the first contact [ms], NaN if none; the link
    stiffness at the contact [N/m])."""
    exp = ImpactExperiment(link_mode=link_mode, covering="rigid",  # type: ignore[arg-type]
                           impact_speed_m_s=SPEED_M_S, **changes)  # type: ignore[arg-type]
    m = simulate_impact(exp, params).metrics
    start = m.phases_s[1][0] * 1e3 if len(m.phases_s) > 1 else math.nan
    return start, m.k_link_n_per_m


def _row(label: str, csl: tuple[float, float] | None, vsl: tuple[float, float]) -> str:
    def ms(x: float) -> str:
        return "none" if math.isnan(x) else f"{x:.1f}"
    c = "—" if csl is None else ms(csl[0])
    return f"| {label} | {c} | {ms(vsl[0])} | {vsl[1]:.0f} |"


def tables() -> str:
    head = ("| change | CSL 2nd contact [ms] | VSL 2nd contact [ms] | VSL K_L at contact [N/m] |\n"
            "|---|---|---|---|")
    rows = [_row("defaults", second_contact_ms("CSL"), second_contact_ms("VSL"))]
    nominal = RigParams()
    for m in (0.04, 0.06, 0.10, 0.12):
        p = replace(nominal, payload_mass_kg=m)
        rows.append(_row(f"payload {m:g} kg (Table 1: 0.08)", second_contact_ms("CSL", p),
                         second_contact_ms("VSL", p)))
    for k in (300.0, 1000.0, 2000.0, 3000.0):
        rows.append(_row(f"VSL K_min {k:g} N/m (eq. 88 at VC; default 140)", None,
                         second_contact_ms("VSL", k_min_n_per_m=k)))
    for lag in (0.2, 0.5, 1.0):
        rows.append(_row(f"pressure regulator lag {lag:g} s (default 0.05)", None,
                         second_contact_ms("VSL", imperfections=Imperfections(
                             pressure_lag_s=lag))))
    law = CONTACTS["rigid"]
    for f in (0.3, 3.0):
        c = replace(law, stiffness=law.stiffness * f)
        rows.append(_row(f"contact stiffness × {f:g}", second_contact_ms("CSL", contact=c),
                         second_contact_ms("VSL", contact=c)))
    for e in (0.3, 0.6):
        c = replace(law, restitution=e)
        rows.append(_row(f"restitution {e:g} (default {law.restitution:g})",
                         second_contact_ms("CSL", contact=c), second_contact_ms("VSL", contact=c)))
    return "\n".join([head, *rows])


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=Path(__file__).parent / "out")
    args = p.parse_args(argv)
    text = (f"Rigid impact at {SPEED_M_S} m/s: the start of the second contact phase after the "
            "first contact (paper: ≈ 10 ms for CSL and VSL).\n\n" + tables() + "\n")
    print(text)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "second_contact.md").write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
