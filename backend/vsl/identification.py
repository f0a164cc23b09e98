"""What :func:`vsl.identify.identify` returns, the names it works with, and its lack-of-fit
verdict.

The verdict (:func:`fit_verdict`) is a residual-to-noise test, per measured channel c:

    ratio_c = RMS(measured_c − model_c) / σ_c,   lack of fit ⇔ max_c ratio_c > 2

with σ_c the noise a correct model would leave (:func:`sensor_noise`): the sensors' stated
noise (:class:`vsl.sensors.SensorNoise`: the encoder's quantisation step/√12 on the hub angle,
the velocity and torque noise; each run's ``strain_gauge_noise_m`` on the tip), combined in
quadrature with what the encoder's steps did through the rig's closed loop (estimated by
:func:`vsl.identify.identify` from re-simulations with the encoder's counts at random offsets).
A model with the right structure leaves ratio ≈ 1 on every channel; a ratio above
:data:`LACK_OF_FIT_RATIO` means the fitted parameters cannot explain the runs (a parameter
that is not fitted, or a dynamic the model lacks, differs on the rig), and the estimates and
their standard errors — which assume a correct model — are not to be trusted. A channel with
no stated noise (σ = 0) is not judged, and a warning says so.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

from vsl.imperfections import Imperfections
from vsl.params import RigParams
from vsl.sensors import SensorNoise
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
LACK_OF_FIT_RATIO = 2.0
"""A channel whose residual RMS exceeds this many times its noise σ shows a lack of fit."""
LACK_OF_FIT_TEST = (f"per channel, RMS(measured − model) / σ > {LACK_OF_FIT_RATIO:g} ⇒ lack of "
                    "fit; σ: the sensors' stated noise with what the encoder's steps did "
                    "through the closed loop")
"""The verdict's test, in words (stored with every verdict)."""
_NOISE_SOURCE = {"q1_rad": "the encoder's quantisation step/√12",
                 "q1_dot_rad_s": "the velocity sensor's noise",
                 "torque_nm": "the current sensor's noise",
                 "tip_deflection_m": "the strain gauges' noise (strain_gauge_noise_m)"}


def sensor_noise(channels: Sequence[str], sensors: SensorNoise,
                 gauge_noise_m: Sequence[tuple[float, int]]) -> dict[str, float]:
    """The stated noise σ of each recorded channel [channel units] (0: none stated).

    ``gauge_noise_m`` holds (``strain_gauge_noise_m``, samples) per run: the tip's σ is their
    RMS over the samples. Channels a rig does not measure have σ = 0.
    """
    n = sum(k for _, k in gauge_noise_m)
    tip = math.sqrt(sum(s * s * k for s, k in gauge_noise_m) / n) if n else 0.0
    step = (2 * math.pi / sensors.encoder_counts_per_rev
            if sensors.encoder_counts_per_rev > 0 else 0.0)
    known = {"q1_rad": step / math.sqrt(12.0), "q1_dot_rad_s": sensors.velocity_noise_rad_s,
             "torque_nm": sensors.torque_noise_nm, "tip_deflection_m": tip}
    return {c: float(known.get(c, 0.0)) for c in channels}


@dataclass(frozen=True)
class Verdict:
    """Whether residuals are consistent with the noise (see the module doc for the test)."""

    lack_of_fit: bool
    """True when some judged channel's residual RMS exceeds ``LACK_OF_FIT_RATIO`` × σ."""
    noise_sigma: dict[str, float]
    """σ per channel [channel units] that the residuals are compared with."""
    noise_ratio: dict[str, float | None]
    """Residual RMS / σ per channel (None: no noise stated, not judged)."""
    warnings: tuple[str, ...]
    """Plain sentences: each channel that fails the test, each that could not be judged."""


def fit_verdict(residual_rms: Mapping[str, float], sensor_sigma: Mapping[str, float],
                loop_sigma: Mapping[str, float] | None = None,
                threshold: float = LACK_OF_FIT_RATIO, *, advice: str | None = None,
                sources: Mapping[str, str] | None = None) -> Verdict:
    """The lack-of-fit verdict on per-channel residual RMS values.

    σ_c = √(sensor_sigma_c² + loop_sigma_c²); a channel with σ_c = 0 is not judged.
    ``advice`` replaces the warning's closing sentence (what to change; the default speaks of
    the plant's parameters) and ``sources`` names where each channel's σ comes from.
    """
    loop = loop_sigma or {}
    sigma = {c: math.hypot(sensor_sigma.get(c, 0.0), loop.get(c, 0.0)) for c in residual_rms}
    ratio: dict[str, float | None] = {}
    warnings: list[str] = []
    for c, rms in residual_rms.items():
        if not sigma[c] > 0:
            ratio[c] = None
            warnings.append(f"{c}: no sensor noise is stated for it, so its residual "
                            f"({rms:.3g}) is not judged")
            continue
        ratio[c] = float(rms / sigma[c]) if math.isfinite(rms) else math.inf
        if not ratio[c] <= threshold:  # type: ignore[operator]
            source = {**_NOISE_SOURCE, **(sources or {})}.get(c, "the sensor's noise")
            warnings.append(
                f"lack of fit on {c}: its residual RMS {rms:.3g} is {ratio[c]:.3g}× the noise "
                f"σ = {sigma[c]:.3g} ({source}), above the {threshold:g}× a correct model "
                "stays within. The fitted parameters cannot explain these runs: a parameter "
                "that is not fitted (or a dynamic the model lacks) differs on the rig, so the "
                "estimates and their standard errors are not to be trusted; "
                + (advice or "fit more of the plant's parameters (any RigParams or plant "
                   "Imperfections field), or check the rig"))
    lack = any(r is not None and not r <= threshold for r in ratio.values())
    return Verdict(lack, sigma, ratio, tuple(warnings))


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
    lack_of_fit: bool = False
    """True when the residuals are inconsistent with the noise (the module doc's test)."""
    noise_sigma: dict[str, float] = field(default_factory=dict)
    """σ per channel the residuals were judged against [channel units]."""
    noise_ratio: dict[str, float | None] = field(default_factory=dict)
    """Residual RMS / σ per channel (≈ 1 for a correct model; None: not judged)."""
    warnings: tuple[str, ...] = ()
    """Plain sentences on what the verdict found (and on channels it could not judge)."""
    method: str = "closed_loop"
    """How the runs were fitted: ``closed_loop`` (the controller re-simulated) or
    ``output_error`` (the open-loop plant on the recorded torque; :mod:`vsl.output_error`)."""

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
            ratio = self.noise_ratio.get(c)
            lines.append(f"  {c:24s} {self.initial_residual_rms[c]:.4g} → "
                         f"{self.residual_rms[c]:.4g}"
                         + (f"  ({ratio:.3g}× noise)" if ratio is not None else ""))
        lines.append(f"lack of fit: {'YES' if self.lack_of_fit else 'no'} ({LACK_OF_FIT_TEST})"
                     f"; method: {self.method}")
        lines.extend(f"warning: {w}" for w in self.warnings)
        return "\n".join(lines)
