"""What a rig's sensors record of an impact run (beyond the paper): the force sensor, the
head's accelerometer, the encoder, the strain gauges and the current sensor, with their noise.

The impact simulation records the plant's true state; :func:`measure_impact` turns it into a
recording like a rig's, so that the contact fit (:mod:`vsl.identify_contact`) is tried on data
like the rig's. The noise levels are assumptions (the paper states none): a piezoelectric
force sensor and accelerometer of a small impact rig, and the motion rig's own sensors.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from vsl._validate import InvalidParameter, check_positive
from vsl.impact import IMPACT_CHANNELS, ImpactResult


@dataclass(frozen=True)
class ImpactSensorNoise:
    """Measurement noise of an impact run's recorded channels."""

    force_noise_n: float = 0.05
    """Standard deviation of the recorded contact force [N]. Assumption: a piezoelectric
    load cell of ±500 N range (≈ 1e-4 of its range)."""
    head_accel_noise_m_s2: float = 0.2
    """Standard deviation of the recorded head acceleration [m/s²] (≈ 0.02 g). Assumption: a
    ±50 g accelerometer."""
    encoder_counts_per_rev: int = 2**17
    """Encoder resolution of the recorded hub angle [counts/rev] (0: exact)."""
    strain_gauge_noise_m: float = 5e-6
    """Standard deviation of the recorded tip deflection [m] (the motion rig's gauges)."""
    torque_noise_nm: float = 1e-3
    """Standard deviation of the recorded motor torque [N·m] (a current sensor)."""

    def __post_init__(self) -> None:
        if not isinstance(self.encoder_counts_per_rev, int) or self.encoder_counts_per_rev < 0:
            raise InvalidParameter("encoder_counts_per_rev",
                                   "encoder_counts_per_rev must be an integer ≥ 0")
        for name in ("force_noise_n", "head_accel_noise_m_s2", "strain_gauge_noise_m",
                     "torque_noise_nm"):
            check_positive(name, getattr(self, name), allow_zero=True)

    def sigma(self, channel: str) -> float:
        """The stated noise σ of a recorded channel [channel units] (0: none stated)."""
        step = (2 * math.pi / self.encoder_counts_per_rev
                if self.encoder_counts_per_rev > 0 else 0.0)
        return {"contact_force_n": self.force_noise_n,
                "head_accel_m_s2": self.head_accel_noise_m_s2,
                "q1_rad": step / math.sqrt(12.0),
                "tip_deflection_m": self.strain_gauge_noise_m,
                "torque_nm": self.torque_noise_nm}.get(channel, 0.0)


def measure_impact(result: ImpactResult, noise: ImpactSensorNoise | None = None,
                   seed: int = 0) -> ImpactResult:
    """``result`` as its sensors would have recorded it (same experiment and metrics): the
    encoder's steps, and white noise drawn from ``seed`` on force, head acceleration, tip
    deflection and torque."""
    noise = ImpactSensorNoise() if noise is None else noise
    rng = np.random.default_rng(seed)
    out = np.array(result.data, dtype=np.float64, copy=True)
    n = out.shape[0]
    if noise.encoder_counts_per_rev > 0:
        step = 2 * math.pi / noise.encoder_counts_per_rev
        i = IMPACT_CHANNELS.index("q1_rad")
        out[:, i] = np.round(out[:, i] / step) * step
    for name in ("contact_force_n", "head_accel_m_s2", "tip_deflection_m", "torque_nm"):
        sd = noise.sigma(name)
        if sd > 0:
            out[:, IMPACT_CHANNELS.index(name)] += rng.normal(0.0, sd, n)
    return replace(result, data=out.astype(np.float32))
