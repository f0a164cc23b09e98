"""ISO/TS 15066 power-and-force-limiting speed limit for transient contact (beyond the paper).

Annex A of ISO/TS 15066:2016 models a transient contact as the robot's and the body region's
effective masses meeting through the region's spring constant k. The energy ½ μ v² must not
exceed F_max²/(2k), so the permissible relative speed is v = F_max / √(μ k), with
μ = (1/m_H + 1/m_R)⁻¹ the reduced mass of the body region m_H and the robot m_R.

Body-region values, from ISO/TS 15066:2016 (Table A.2: maximum permissible quasi-static force;
Table A.3: effective mass and spring constant). Check them against your copy of the standard:

| region | F_max quasi-static [N] | effective mass [kg] | spring constant [N/mm] |
|---|---|---|---|
| skull and forehead | 130 | 4.4 | 150 |
| face | 65 | 4.4 | 75 |
| back of the hand | 140 | 0.6 | 75 |
| chest | 140 | 40 | 25 |

For most regions the standard allows transient forces of twice the quasi-static value. **For
the skull and forehead and for the face it gives no transient allowance: contact with the
head is to be avoided altogether**, so :func:`transient_speed_limit` refuses those regions
unless ``allow_head=True``, in which case it applies the quasi-static force limit (no factor 2)
as a conservative bound. This is why the paper's HIC-based limit, not ISO/TS 15066, is what
justifies head impacts in a VSL test bench.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from vsl._validate import InvalidParameter, check_positive


@dataclass(frozen=True)
class BodyRegion:
    """One body region of ISO/TS 15066 Annex A."""

    name: str
    max_force_quasi_static_n: float
    """Maximum permissible quasi-static contact force [N] (Table A.2)."""
    effective_mass_kg: float
    """Effective mass of the body region [kg] (Table A.3)."""
    spring_constant_n_per_m: float
    """Effective spring constant [N/m] (Table A.3, given there in N/mm)."""
    transient_allowed: bool
    """Whether the standard gives a transient-contact allowance (2× the quasi-static force)."""


BODY_REGIONS: dict[str, BodyRegion] = {
    "skull_forehead": BodyRegion("skull and forehead", 130.0, 4.4, 150e3, False),
    "face": BodyRegion("face", 65.0, 4.4, 75e3, False),
    "back_of_hand": BodyRegion("back of the hand", 140.0, 0.6, 75e3, True),
    "chest": BodyRegion("chest", 140.0, 40.0, 25e3, True),
}


def transient_speed_limit(region: str, robot_mass_kg: float, *, allow_head: bool = False) -> float:
    """Largest relative speed [m/s] for a transient contact: v = F_max / √(μ k).

    Parameters
    ----------
    region : str
        A key of :data:`BODY_REGIONS`.
    robot_mass_kg : float
        Effective mass of the robot at the contact [kg] (e.g. eq. (60)'s M_R).
    allow_head : bool
        For "skull_forehead" and "face", where the standard allows no transient contact,
        compute the bound with the quasi-static force instead of refusing.

    Raises
    ------
    ValueError
        For an unknown region, a non-positive mass, or a head region without ``allow_head``.
    """
    if region not in BODY_REGIONS:
        raise InvalidParameter(
            "region", f"region must be one of {sorted(BODY_REGIONS)}, got {region!r}")
    m_r = check_positive("robot_mass_kg", robot_mass_kg)
    body = BODY_REGIONS[region]
    if not body.transient_allowed and not allow_head:
        raise ValueError(
            f"ISO/TS 15066 permits no transient contact with the {body.name}; pass "
            "allow_head=True for the conservative quasi-static bound"
        )
    f_max = body.max_force_quasi_static_n * (2.0 if body.transient_allowed else 1.0)
    mu = 1.0 / (1.0 / body.effective_mass_kg + 1.0 / m_r)
    return f_max / math.sqrt(mu * body.spring_constant_n_per_m)
