"""Physical parameters of the single-link VSL rig (paper Table 1 plus documented assumptions)."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

from vsl._validate import InvalidParameter, check_finite, check_in_range, check_positive


@dataclass(frozen=True)
class RigParams:
    """The rig: a motor hub driving a parallel-guided variable stiffness link with a payload.

    ``RigParams()`` is the paper's rig. Values marked *Table 1* are the paper's; every other
    value is an assumption the paper does not give, with the reason in its docstring.
    All values are SI.
    """

    motor_inertia_kg_m2: float = 0.00227
    """I_h, inertia of the motor hub about the joint axis [kg·m²]. Table 1."""

    link_mass_kg: float = 0.2
    """m_l, mass of each side of the parallel-guided link [kg]. Table 1 ("0.2 each").
    Placed at the centroid of the PRB middle segment, as eq. (5) does."""

    payload_mass_kg: float = 0.08
    """m_p, payload mass at the link tip [kg]. Table 1."""

    flexible_length_m: float = 0.22
    """L, length of the flexible (jamming) section [m]. Table 1."""

    total_length_m: float = 0.31
    """Joint axis to payload [m]. Table 1. Fixes r_p = total_length_m - flexible_length_m."""

    hub_radius_m: float = 0.09
    """r_b, joint axis to the clamped root of the flexible section [m]. Assumption: the paper
    gives no value; the payload is lumped at the tip of the flexible section, so r_b = r_p =
    total − flexible length = 0.09 m."""

    prb_gamma: float = 0.85
    """γ, characteristic radius factor of the PRBM [-]. Assumption: 0.85 is Howell's usual value
    for fixed-guided beams; the paper gives none."""

    link_inertia_kg_m2: float | None = None
    """I_L, inertia of each PRB middle segment about its centroid [kg·m²]. ``None`` derives it as
    a slender rod, m_l (γL)² / 12 (assumption: the paper gives no value)."""

    payload_inertia_kg_m2: float = 1.6e-5
    """I_p, payload inertia about its centre [kg·m²]. Assumption: a 0.08 kg disc of 20 mm
    radius, ½ m r²; the paper gives no value."""

    link_damping_nms_per_rad: float = 0.0076
    """Viscous damping of the PRB torsion q2, as a torque on the four springs together
    [N·m·s/rad]. Assumption: about 2 % of critical for the softest link (the paper only says
    flexible links "usually have internal damping")."""

    k_link_min_n_per_m: float = 140.0
    """K_min, softest lateral link stiffness [N/m]. Table 1 (measured)."""

    k_link_max_n_per_m: float = 3900.0
    """K_max, stiffest lateral link stiffness [N/m]. Table 1 (measured)."""

    pressure_max_pa: float = 80_000.0
    """Largest vacuum pressure difference the regulator delivers [Pa]. Assumption: 80 kPa, where
    eq. (18) gives 4016 N/m ≥ K_max, so the whole measured range is reachable."""

    motor_torque_limit_nm: float = 1.5
    """Saturation of the motor torque command [N·m]. Assumption: a small geared servo; the
    motion test needs < 0.2 N·m, so the limit only matters on faults and impacts."""

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if value is None:
                continue
            check_finite(f.name, value)
        for name in (
            "motor_inertia_kg_m2",
            "payload_mass_kg",
            "flexible_length_m",
            "total_length_m",
            "k_link_min_n_per_m",
            "k_link_max_n_per_m",
            "pressure_max_pa",
            "motor_torque_limit_nm",
        ):
            check_positive(name, getattr(self, name))
        for name in ("link_mass_kg", "payload_inertia_kg_m2", "link_damping_nms_per_rad",
                     "hub_radius_m"):
            check_positive(name, getattr(self, name), allow_zero=True)
        if self.link_inertia_kg_m2 is not None:
            check_positive("link_inertia_kg_m2", self.link_inertia_kg_m2, allow_zero=True)
        check_in_range("prb_gamma", self.prb_gamma, 0.0, 1.0, low_open=True)
        if self.total_length_m <= self.flexible_length_m:
            raise InvalidParameter("total_length_m", "total_length_m must exceed flexible_length_m "
                f"(got {self.total_length_m} ≤ {self.flexible_length_m})"
            )
        if self.k_link_max_n_per_m <= self.k_link_min_n_per_m:
            raise InvalidParameter(
                "k_link_max_n_per_m", "k_link_max_n_per_m must exceed k_link_min_n_per_m "
                f"(got {self.k_link_max_n_per_m} ≤ {self.k_link_min_n_per_m})"
            )

    # Derived geometry (eqs. 3-4) -------------------------------------------------------
    @property
    def payload_radius_m(self) -> float:
        """r_p, so that the undeflected payload sits at r_p + L = total length [m]."""
        return self.total_length_m - self.flexible_length_m

    @property
    def link_inertia(self) -> float:
        """I_L actually used [kg·m²]: the given value, or the slender-rod estimate."""
        if self.link_inertia_kg_m2 is not None:
            return self.link_inertia_kg_m2
        seg = self.prb_gamma * self.flexible_length_m
        return self.link_mass_kg * seg * seg / 12.0

    @property
    def natural_frequency_softest_hz(self) -> float:
        """The paper's estimate √(K_min/m_p)/2π [Hz] (6.65 Hz for Table 1)."""
        return math.sqrt(self.k_link_min_n_per_m / self.payload_mass_kg) / (2 * math.pi)

    def with_nominal_errors(self, payload_scale: float, inertia_scale: float) -> RigParams:
        """The rig as a controller believes it: payload and hub inertia scaled.

        Parameters
        ----------
        payload_scale, inertia_scale : float
            Nominal/true ratio of the payload mass and of the motor hub inertia (> 0).
        """
        check_positive("payload_scale", payload_scale)
        check_positive("inertia_scale", inertia_scale)
        return replace(
            self,
            payload_mass_kg=self.payload_mass_kg * payload_scale,
            payload_inertia_kg_m2=self.payload_inertia_kg_m2 * payload_scale,
            motor_inertia_kg_m2=self.motor_inertia_kg_m2 * inertia_scale,
        )
