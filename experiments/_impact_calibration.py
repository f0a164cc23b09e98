"""Findings of the paper's impact test (§4.3) measured on simulated impacts, and the search of
the contact laws that reproduce them (``02_impact_test.py --calibrate``).

The contact laws of :data:`vsl.contact.CONTACTS` are a CALIBRATION: the paper gives no contact
parameters, so k, n and e are chosen here as the most robust point of a grid on which the
simulation shows what §4.3 reports. A test that checks these findings with the default laws is
a regression guard of the calibration, not a validation of the model.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np

from vsl.contact import ContactLaw
from vsl.impact import ImpactExperiment, ImpactResult, simulate_impacts
from vsl.params import RigParams


@dataclass(frozen=True)
class Findings:
    """What §4.3 reports about one covering, measured on a CSL and a VSL impact at one speed."""

    csl_phases: int
    vsl_phases: int
    first_phase_ms: float
    """CSL's first contact phase [ms]."""
    second_start_ms: float
    """Start of CSL's second phase after the first contact [ms] (NaN if there is none)."""
    second_duration_ms: float
    """CSL's second phase [ms] (NaN if there is none)."""
    first_phase_hic_ratio: float
    """VSL/CSL HIC15 of the first phase [-]."""
    hic_ratio: float
    """VSL/CSL HIC15 of the whole record [-]."""
    force_ratio: float
    """VSL/CSL peak contact force [-]."""
    later_force_ratio: float
    """VSL/CSL peak force after each one's first phase (NaN if CSL has none) [-]."""
    csl_later_to_first_force: float
    """CSL's peak force after its first phase over its peak force [-]."""
    both_cut: bool
    """Both impacts crossed the 5 N threshold (the torque was cut)."""


def _later_peak_force(r: ImpactResult) -> float:
    if not r.metrics.phases_s:
        return 0.0
    later = r.t > r.metrics.phases_s[0][1] + 1e-9
    return float(np.max(r.contact_force_n[later], initial=0.0))


def findings(csl: ImpactResult, vsl: ImpactResult) -> Findings:
    c, v = csl.metrics, vsl.metrics
    second = c.phases_s[1] if len(c.phases_s) > 1 else (math.nan, math.nan)
    f2_csl = _later_peak_force(csl)
    return Findings(
        csl_phases=len(c.phases_s), vsl_phases=len(v.phases_s),
        first_phase_ms=c.first_phase_duration_s * 1e3, second_start_ms=second[0] * 1e3,
        second_duration_ms=(second[1] - second[0]) * 1e3,
        first_phase_hic_ratio=v.hic15_first_phase / c.hic15_first_phase,
        hic_ratio=v.hic15 / c.hic15, force_ratio=v.peak_force_n / c.peak_force_n,
        later_force_ratio=_later_peak_force(vsl) / f2_csl if f2_csl > 0 else math.nan,
        csl_later_to_first_force=f2_csl / c.peak_force_n,
        both_cut=c.torque_cut_by == v.torque_cut_by == "force_threshold")


def rigid_checks(f: Findings) -> dict[str, bool]:
    """The paper's rigid impact (§4.3, Figs. 15–16), as checks on :class:`Findings`."""
    return {
        "two phases": f.csl_phases == 2,
        "1st ≈ 4 ms": 3.0 <= f.first_phase_ms <= 5.0,
        "2nd at ≈ 10 ms": 7.0 <= f.second_start_ms <= 13.0,
        "VSL ≈ CSL in 1st": 0.9 <= f.first_phase_hic_ratio <= 1.0,
        "VSL < CSL in 2nd": f.later_force_ratio < 1.0,
    }


def foam_checks(f: Findings, rigid_hic_ratio: float) -> dict[str, bool]:
    """The paper's soft impact (§4.3, Figs. 17–18), as checks on :class:`Findings`."""
    return {
        "one phase": f.csl_phases == f.vsl_phases == 1,
        "torque cut": f.both_cut,
        "reduction > rigid's": f.hic_ratio < rigid_hic_ratio,
        "VSL lowers F": f.force_ratio < 1.0,
    }


RIGID_GRID: tuple[tuple[float, tuple[float, ...]], ...] = (
    (1.5, (5e6, 6.5e6, 8e6, 1e7, 1.25e7, 1.6e7)),
    (1.0, (1e5, 1.5e5, 2e5)),
)
"""(exponent n, stiffnesses k [N/m^n]) searched for the bare contact on silicone."""
RIGID_RESTITUTIONS = (0.4, 0.45, 0.5, 0.55, 0.6, 0.65, 0.7)
FOAM_GRID: tuple[tuple[float, tuple[float, ...]], ...] = (
    (1.0, (700.0, 1000.0, 1500.0, 2000.0, 3000.0)),
    (1.5, (1e4, 2e4, 4e4)),
)
FOAM_RESTITUTIONS = (0.1, 0.2, 0.3, 0.35, 0.4)


def evaluate(params: RigParams, covering: Literal["rigid", "foam"], laws: list[ContactLaw],
             speed: float = 0.31) -> list[Findings]:
    exps = [ImpactExperiment(link_mode=m, covering=covering, contact=law, impact_speed_m_s=speed)
            for law in laws for m in ("CSL", "VSL")]
    res = simulate_impacts(exps, params=params)
    return [findings(res[2 * i], res[2 * i + 1]) for i in range(len(laws))]


def _grid(grid: tuple[tuple[float, tuple[float, ...]], ...],
          restitutions: tuple[float, ...]) -> list[ContactLaw]:
    return [ContactLaw(k, n, e) for n, ks in grid for k in ks for e in restitutions]


def _robustness(laws: list[ContactLaw], ok: list[bool]) -> list[int]:
    """How many of each law's grid neighbours (same n, adjacent k or e) also pass."""
    index = {(law.exponent, law.stiffness, law.restitution): good
             for law, good in zip(laws, ok, strict=True)}
    ks = {n: sorted({x.stiffness for x in laws if x.exponent == n}) for n in
          {x.exponent for x in laws}}
    es = sorted({x.restitution for x in laws})
    out = []
    for law in laws:
        i, j = ks[law.exponent].index(law.stiffness), es.index(law.restitution)
        near = [(ks[law.exponent][a], es[b]) for a, b in
                ((i - 1, j), (i + 1, j), (i, j - 1), (i, j + 1))
                if 0 <= a < len(ks[law.exponent]) and 0 <= b < len(es)]
        out.append(sum(index[(law.exponent, k, e)] for k, e in near))
    return out


def calibrate(params: RigParams) -> str:
    """Grid search of each covering's law against the paper's qualitative findings.

    A law passes when every check holds; among those passing, the one with most passing grid
    neighbours is chosen (the finding should not hinge on the exact value), then the closest
    to the paper's 4 ms first phase and 10 ms to the second phase.
    """
    out = []
    rigid_laws = _grid(RIGID_GRID, RIGID_RESTITUTIONS)
    rigid = evaluate(params, "rigid", rigid_laws)
    checks = [rigid_checks(f) for f in rigid]
    ok = [all(c.values()) for c in checks]
    near = _robustness(rigid_laws, ok)
    cols = list(checks[0])
    out.append("| n | k [N/m^n] | e | phases C/V | 1st [ms] | 2nd at [ms] | 2nd [ms] | F2/F1 "
               "| VSL/CSL 1st HIC | VSL/CSL later F | " + " | ".join(cols)
               + " | passing neighbours |")
    out.append("|---" * (11 + len(cols)) + "|")
    for law, f, c, nb in zip(rigid_laws, rigid, checks, near, strict=True):
        out.append(f"| {law.exponent:g} | {law.stiffness:.3g} | {law.restitution:g} | "
                   f"{f.csl_phases}/{f.vsl_phases} | {f.first_phase_ms:.2f} | "
                   f"{f.second_start_ms:.1f} | {f.second_duration_ms:.1f} | "
                   f"{f.csl_later_to_first_force:.2f} | {f.first_phase_hic_ratio:.3f} | "
                   f"{f.later_force_ratio:.2f} | "
                   + " | ".join("✓" if c[k] else "✗" for k in cols) + f" | {nb} |")
    best = _choose(ok, near, lambda i: abs(rigid[i].first_phase_ms - 4.0)
                   + abs(rigid[i].second_start_ms - 10.0) / 3.0)
    rigid_ratio = rigid[best].hic_ratio if best is not None else 1.0
    out.append(f"chosen rigid: {_describe(rigid_laws, best)} (VSL/CSL HIC15 {rigid_ratio:.3f})")

    foam_laws = _grid(FOAM_GRID, FOAM_RESTITUTIONS)
    foam = evaluate(params, "foam", foam_laws)
    checks = [foam_checks(f, rigid_ratio) for f in foam]
    ok = [all(c.values()) for c in checks]
    near = _robustness(foam_laws, ok)
    cols = list(checks[0])
    out.append("\n| n | k [N/m^n] | e | phases C/V | CSL 1st [ms] | CSL F2/F1 | VSL/CSL HIC "
               "| VSL/CSL F | " + " | ".join(cols) + " | passing neighbours |")
    out.append("|---" * (9 + len(cols)) + "|")
    for law, f, c, nb in zip(foam_laws, foam, checks, near, strict=True):
        out.append(f"| {law.exponent:g} | {law.stiffness:.3g} | {law.restitution:g} | "
                   f"{f.csl_phases}/{f.vsl_phases} | {f.first_phase_ms:.1f} | "
                   f"{f.csl_later_to_first_force:.2f} | {f.hic_ratio:.2f} | {f.force_ratio:.2f} | "
                   + " | ".join("✓" if c[k] else "✗" for k in cols) + f" | {nb} |")
    best = _choose(ok, near, lambda i: foam_laws[i].restitution)  # foam: e low
    out.append(f"chosen foam: {_describe(foam_laws, best)}")
    return "\n".join(out)


def _choose(ok: list[bool], near: list[int], closeness: Callable[[int], float]) -> int | None:
    passing = [i for i, good in enumerate(ok) if good]
    return min(passing, key=lambda i: (-near[i], closeness(i))) if passing else None


def _describe(laws: list[ContactLaw], i: int | None) -> str:
    if i is None:
        return "none passes every check"
    law = laws[i]
    return f"n = {law.exponent:g}, k = {law.stiffness:.4g} N/m^n, e = {law.restitution:g}"
