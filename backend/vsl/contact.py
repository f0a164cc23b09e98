"""Contact laws, the dummy head, and the segmentation of a contact force into phases (§4.3).

The paper gives the head (2.5 kg aluminium with a silicone skin, on a 10 N·m/rad neck spring,
Table 1) but no contact parameters. The contact laws of :data:`CONTACTS` are therefore a
CALIBRATION, not a measurement: ``experiments/02_impact_test.py --calibrate`` searches a grid of
(k, n, e) for the laws under which the simulation shows what §4.3 reports, and
``--sensitivity`` shows how the conclusions move away from them. Tests that check those
findings with these laws are regression guards of the calibration, not validations.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike

from vsl._validate import check_in_range, check_positive, finite_array


def hunt_crossley_alpha(restitution: float) -> float:
    """The product α = λ·v of the Hunt–Crossley law that gives restitution e exactly.

    A mass m striking F = k δ^n (1 + λ δ̇) at speed v obeys, in u = δ̇/v,
    u du/dξ = −ξ^n (1 + α u) with ξ = δ (k/(m v²))^{1/(n+1)}. The variables separate:
    G(u) = u/α − ln(1 + α u)/α² changes by the same ξ_max^{n+1}/(n+1) while compressing
    (u: 1 → 0) as while restoring (u: 0 → −e), so G(−e) = G(1), i.e.

        α − ln(1 + α) = −α e − ln(1 − α e),

    whatever k, m and n (the force stays ≥ 0 throughout, since 1 − α e > 0). For e → 1 this
    gives the small-damping approximation α ≈ 3(1 − e)/2; at e = 0.6 that approximation is
    9 % low in α and delivers e ≈ 0.7. Solved here by bracketed root finding (relative 1e-13)
    in s = −ln(1 − α e).
    """
    from scipy.optimize import brentq  # here: scipy.optimize costs every process 0.2 s to import

    e = check_in_range("restitution", restitution, 0.0, 1.0, low_open=True)
    if e == 1.0:
        return 0.0

    # in s = −ln(1 − α e) ∈ (0, ∞), so that α e → 1 (small e) stays representable
    def alpha_of(s: float) -> float:
        return -math.expm1(-s) / e

    def gap(s: float) -> float:  # ÷ s² removes the trivial root s = 0
        a = alpha_of(s)
        return (a - math.log1p(a) + a * e - s) / (s * s)

    s_root = brentq(gap, 1e-7, 1.0 / e + 2.0, xtol=1e-15, rtol=1e-13)
    return float(alpha_of(s_root))


@dataclass(frozen=True)
class ContactLaw:
    """Hunt–Crossley contact: F = k δ^n (1 + λ δ̇), F ≥ 0, with λ = α(e) / v_impact.

    α(e) is the exact solution of :func:`hunt_crossley_alpha`, so that a free mass striking
    the law at ``v_impact`` rebounds with restitution e, for any n. The planned impact speed
    stands for v_impact (the speed at first touch differs by the arm's small tracking error).
    """

    stiffness: float
    """k [N/m^n]."""
    exponent: float
    """n [-]: 1.5 for Hertzian contact of curved solids, 1 for a compressed foam layer."""
    restitution: float
    """Coefficient of restitution e [-] at the impact speed."""
    description: str = ""

    def __post_init__(self) -> None:
        check_positive("stiffness", self.stiffness)
        check_in_range("exponent", self.exponent, 1.0, 3.0)
        check_in_range("restitution", self.restitution, 0.0, 1.0, low_open=True)

    def damping_factor(self, impact_speed_m_s: float) -> float:
        """λ [s/m] of the Hunt–Crossley law for this impact speed."""
        v = check_positive("impact_speed_m_s", impact_speed_m_s)
        return _alpha(self.restitution) / v


@lru_cache(maxsize=256)
def _alpha(restitution: float) -> float:
    return hunt_crossley_alpha(restitution)


CONTACTS: dict[str, ContactLaw] = {
    "rigid": ContactLaw(
        stiffness=1.0e7, exponent=1.5, restitution=0.45,
        description="bare arm on the head's silicone skin: Hertzian (n = 1.5, a rounded "
        "aluminium payload on a few mm of silicone over aluminium). CALIBRATION, not a "
        "measurement: k and e were chosen by the grid search of `experiments/02_impact_test.py "
        "--calibrate` as the most robust law that reproduces the paper's rigid impact at "
        "0.31 m/s (two phases, the first ≈ 4 ms, the second ≈ 10 ms after contact, VSL ≈ CSL "
        "in the first and lower in the second). e = 0.45 lies in the range of silicone "
        "(0.4–0.7); the second phase exists only for e ≈ 0.4–0.5.",
    ),
    "foam": ContactLaw(
        stiffness=1500.0, exponent=1.0, restitution=0.35,
        description="foam pad on the arm: a linear spring (n = 1, ≈ 20 mm of soft "
        "polyurethane foam) with heavy loss. CALIBRATION, not a measurement: k and e were "
        "chosen by the grid search of `experiments/02_impact_test.py --calibrate` as the most "
        "robust law that reproduces the paper's soft impact at 0.31 m/s (one contact phase, "
        "the torque cut by the 5 N threshold, a larger VSL-vs-CSL reduction than the rigid "
        "impact's); lower e (≤ 0.2) gives CSL a second contact.",
    ),
}
"""The two coverings of §4.3. CALIBRATED to the paper's qualitative findings at 0.31 m/s (grid
search of ``experiments/02_impact_test.py --calibrate``; each law was the grid point passing
every check with the most passing neighbours):

- ``"rigid"``: n = 1.5 (Hertz), k = 1e7 N/m^1.5, e = 0.45 — CSL: two phases, the first
  4.1 ms, the second from 9.1 ms; VSL/CSL first-phase HIC15 0.986.
- ``"foam"``: n = 1, k = 1500 N/m, e = 0.35 — one phase of ≈ 45 ms (CSL) and ≈ 59 ms (VSL),
  both cut by the 5 N threshold; VSL/CSL HIC15 0.64, peak force 0.93.

The paper measured neither; other values within the passing region (rigid: k 8e6–1.25e7,
e 0.4–0.5; foam: k 1000–2000 N/m, e 0.3–0.4) would serve as well.
"""


@dataclass(frozen=True)
class HeadParams:
    """The dummy head of §4.1 on its neck spring, moving along the arm's path at contact."""

    mass_kg: float = 2.5
    """Head mass [kg] (Table 1)."""
    neck_stiffness_nm_per_rad: float = 10.0
    """Torsional neck stiffness [N·m/rad] (Table 1)."""
    neck_lever_m: float = 0.1
    """From the neck pivot to the contact point [m]. Assumption: the paper gives none; 0.1 m
    is a typical head's centre height above the neck. The neck acts as 10/0.1² = 1000 N/m."""
    neck_damping_ratio: float = 0.1
    """Damping ratio of the head on its neck [-]. Assumption (a rubber-mounted spring)."""

    def __post_init__(self) -> None:
        check_positive("mass_kg", self.mass_kg)
        check_positive("neck_stiffness_nm_per_rad", self.neck_stiffness_nm_per_rad)
        check_positive("neck_lever_m", self.neck_lever_m)
        check_in_range("neck_damping_ratio", self.neck_damping_ratio, 0.0, 2.0)

    @property
    def translational_stiffness_n_per_m(self) -> float:
        """Neck stiffness seen at the contact point [N/m]: κ / r²."""
        return self.neck_stiffness_nm_per_rad / self.neck_lever_m**2

    @property
    def damping_n_s_per_m(self) -> float:
        """Neck damping at the contact point [N·s/m]."""
        return 2 * self.neck_damping_ratio * math.sqrt(
            self.translational_stiffness_n_per_m * self.mass_kg)


def contact_phases(
    force_n: ArrayLike, sample_rate_hz: float, threshold_n: float = 0.05,
    merge_gap_s: float = 2e-4,
) -> list[tuple[int, int]]:
    """Sample index ranges [start, end] where the force exceeds ``threshold_n``.

    Gaps shorter than ``merge_gap_s`` (contact chatter) do not split a phase.
    """
    f = finite_array("force_n", force_n)
    fs = check_positive("sample_rate_hz", sample_rate_hz)
    check_positive("threshold_n", threshold_n)
    gap = round(check_positive("merge_gap_s", merge_gap_s, allow_zero=True) * fs)
    on = np.flatnonzero(f > threshold_n)
    if on.size == 0:
        return []
    breaks = np.flatnonzero(np.diff(on) > gap + 1)
    starts = np.concatenate([[on[0]], on[breaks + 1]])
    ends = np.concatenate([on[breaks], [on[-1]]])
    return [(int(a), int(b)) for a, b in zip(starts, ends, strict=True)]
