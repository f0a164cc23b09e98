"""What :func:`vsl.identify.identify` returns, and the names it works with."""

from __future__ import annotations

from dataclasses import dataclass, field

from vsl.imperfections import Imperfections
from vsl.params import RigParams
from vsl.twin import PLANT_IMPERFECTIONS, RigModel

DEFAULT_FIT: tuple[str, ...] = ("coulomb_friction_nm", "viscous_friction_nms_per_rad",
                                "payload_mass_kg", "link_damping_nms_per_rad")
"""The parameters :func:`identify` fits unless told otherwise."""

MEASURED_CHANNELS: tuple[str, ...] = ("q1_rad", "q1_dot_rad_s", "torque_nm", "tip_deflection_m")
"""The channels a rig measures and the fit compares."""

CONTROLLER_FIELDS = ("nominal_payload_scale", "nominal_inertia_scale")
"""Imperfections that describe the controller's belief, fixed by each run."""
SENSOR_FIELDS = ("encoder_counts_per_rev", "strain_gauge_noise_m")
"""Imperfections that describe the sensors; the re-simulation's are ideal."""


@dataclass(frozen=True)
class Identification:
    """The result of :func:`identify`."""

    fit: tuple[str, ...]
    """The parameters asked for, in order."""
    params: RigParams
    """The starting ``RigParams`` with the identified values in place."""
    imperfections: Imperfections
    """The starting ``Imperfections`` with the identified values in place."""
    estimates: dict[str, float]
    """Identified value of each identifiable name (SI units of the field)."""
    stderr: dict[str, float]
    """Standard error of each identifiable name (same units)."""
    initial: dict[str, float]
    """Each name's starting value."""
    not_identifiable: dict[str, str]
    """Names the runs cannot determine, with the reason; they keep their starting values."""
    residual_rms: dict[str, float]
    """RMS of measured − model per channel after the fit (channel units)."""
    initial_residual_rms: dict[str, float]
    """The same with the starting parameters."""
    correlation: list[list[float]]
    """Correlation matrix of the estimates (order of ``estimates``)."""
    n_runs: int
    n_samples: int
    """Samples per channel over all runs."""
    evaluations: int
    """Simulations of the whole set of runs."""
    success: bool
    message: str
    channels: tuple[str, ...] = MEASURED_CHANNELS
    weights: dict[str, float] = field(default_factory=dict)
    """Noise level per channel the second fit weighted by (1/σ) [channel units]."""

    def model(self) -> RigModel:
        """The identified plant as a :class:`vsl.twin.RigModel` (fitted plant imperfections
        only; the rest stay each run's own)."""
        imps = {n: self.estimates[n] for n in self.estimates if n in PLANT_IMPERFECTIONS}
        return RigModel(self.params, imps)

    def summary(self) -> str:
        """A plain-text table of estimates, standard errors and residuals."""
        lines = [f"{'parameter':34s} {'start':>12s} {'estimate':>12s} {'stderr':>10s}"]
        for name in self.fit:
            if name in self.estimates:
                lines.append(f"{name:34s} {self.initial[name]:12.5g} "
                             f"{self.estimates[name]:12.5g} {self.stderr[name]:10.2g}")
            else:
                lines.append(f"{name:34s} {self.initial[name]:12.5g}  not identifiable: "
                             f"{self.not_identifiable[name]}")
        lines.append("channel residual RMS (before → after):")
        for c in self.channels:
            lines.append(f"  {c:24s} {self.initial_residual_rms[c]:.4g} → "
                         f"{self.residual_rms[c]:.4g}")
        return "\n".join(lines)
