"""How a simulated plant differs from the ideal model its controller assumes (beyond the paper).

:class:`Imperfections` is part of every motion and impact experiment: motor friction, the
controller's mistaken beliefs about the payload and hub, the sensors' resolution and noise, the
pressure regulator's lag and a load torque. ``vsl.sim`` re-exports it.
"""

from __future__ import annotations

from dataclasses import dataclass

from vsl._validate import InvalidParameter, check_finite, check_positive


@dataclass(frozen=True)
class Imperfections:
    """How the simulated plant differs from the ideal model the controller assumes.

    Defaults are assumptions for a small geared servo rig (the paper gives none of these).
    """

    coulomb_friction_nm: float = 0.02
    """Motor Coulomb friction [N·m], about the peak torque the motion test needs; against the
    feedback-linearised PD's stiffness M̄·K_P ≈ 0.09 N·m/rad it leaves ≈ 0.2 rad of error, the
    "large tracking error" of the paper's PD."""
    viscous_friction_nms_per_rad: float = 0.01
    """Motor viscous friction [N·m·s/rad]."""
    friction_smoothing_rad_s: float = 0.005
    """Coulomb friction is Fc·tanh(q̇1/v_s); v_s [rad/s] keeps the plant non-stiff for RK4."""
    nominal_payload_scale: float = 0.8
    """Payload mass the controller assumes ÷ the true one [-] (a 20 % under-estimate)."""
    nominal_inertia_scale: float = 0.9
    """Hub inertia the controller assumes ÷ the true one [-]."""
    encoder_counts_per_rev: int = 2**17
    """Encoder resolution [counts/rev] (0 disables quantisation); a 17-bit encoder."""
    strain_gauge_noise_m: float = 5e-6
    """Standard deviation of the tip deflection measured by the strain gauges [m]."""
    pressure_lag_s: float = 0.05
    """Time constant of the pressure regulator's first-order response [s] (0: ideal)."""
    disturbance_torque_nm: float = 0.0
    """A constant external torque on the motor shaft [N·m] (e.g. a load; 0 by default)."""

    def __post_init__(self) -> None:
        check_finite("disturbance_torque_nm", self.disturbance_torque_nm)
        for name in ("coulomb_friction_nm", "viscous_friction_nms_per_rad",
                     "strain_gauge_noise_m", "pressure_lag_s"):
            check_positive(name, getattr(self, name), allow_zero=True)
        for name in ("friction_smoothing_rad_s", "nominal_payload_scale",
                     "nominal_inertia_scale"):
            check_positive(name, getattr(self, name))
        if not isinstance(self.encoder_counts_per_rev, int) or self.encoder_counts_per_rev < 0:
            raise InvalidParameter(
                "encoder_counts_per_rev", "encoder_counts_per_rev must be an integer ≥ 0, "
                f"got {self.encoder_counts_per_rev!r}"
            )

    @classmethod
    def none(cls) -> Imperfections:
        """An ideal plant: exact nominal model, no friction, perfect sensors, instant pressure."""
        return cls(coulomb_friction_nm=0.0, viscous_friction_nms_per_rad=0.0,
                   nominal_payload_scale=1.0, nominal_inertia_scale=1.0,
                   encoder_counts_per_rev=0, strain_gauge_noise_m=0.0, pressure_lag_s=0.0)
