"""What a rig's sensors report of a run: the recorded channels with their noise (beyond the paper).

The simulator records the plant's true state; a real rig records what its encoder, tachometer
(or differentiated encoder), current sensor and strain gauges measure. :func:`measure` turns a
simulated run into such a recording, so that identification is tried on data like the rig's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from vsl._validate import InvalidParameter, check_positive
from vsl.experiment import gauge_noise
from vsl.sim import CHANNELS, MotionResult


@dataclass(frozen=True)
class SensorNoise:
    """Measurement noise of the recorded channels (defaults: a small servo rig)."""

    encoder_counts_per_rev: int = 2**17
    """Encoder resolution of the recorded hub angle [counts/rev] (0: exact)."""
    velocity_noise_rad_s: float = 1e-3
    """Standard deviation of the recorded hub velocity [rad/s]."""
    torque_noise_nm: float = 1e-3
    """Standard deviation of the recorded motor torque [N·m] (a current sensor)."""

    def __post_init__(self) -> None:
        if not isinstance(self.encoder_counts_per_rev, int) or self.encoder_counts_per_rev < 0:
            raise InvalidParameter("encoder_counts_per_rev",
                                   "encoder_counts_per_rev must be an integer ≥ 0")
        for name in ("velocity_noise_rad_s", "torque_noise_nm"):
            check_positive(name, getattr(self, name), allow_zero=True)


def measure_samples(data: np.ndarray, noise: SensorNoise, rng: np.random.Generator,
                    gauge_noise_m: np.ndarray) -> np.ndarray:
    """``data`` (columns :data:`vsl.sim.CHANNELS`) as the sensors report it (a new array).

    The tip deflection gets ``gauge_noise_m``, the noise the controller itself read (a rig
    records the same strain-gauge signal its controller uses).
    """
    out = np.array(data, dtype=np.float64, copy=True)
    n = out.shape[0]
    if noise.encoder_counts_per_rev > 0:
        step = 2 * math.pi / noise.encoder_counts_per_rev
        i = CHANNELS.index("q1_rad")
        out[:, i] = np.round(out[:, i] / step) * step
    for name, sd in (("q1_dot_rad_s", noise.velocity_noise_rad_s),
                     ("torque_nm", noise.torque_noise_nm)):
        if sd > 0:
            out[:, CHANNELS.index(name)] += rng.normal(0.0, sd, n)
    out[:, CHANNELS.index("tip_deflection_m")] += gauge_noise_m[:n]
    return out


def measure(result: MotionResult, noise: SensorNoise | None = None, seed: int = 0) -> MotionResult:
    """A simulated run as its sensors would have recorded it (same metrics and experiment):
    the encoder's steps, velocity and torque noise drawn from ``seed``, and on the tip
    deflection the strain-gauge noise of the run's own imperfections, as its controller read it.
    """
    noise = SensorNoise() if noise is None else noise
    n = result.data.shape[0]
    data = measure_samples(result.data, noise, np.random.default_rng(seed),
                           gauge_noise(result.experiment, n))
    return replace(result, data=data.astype(np.float32))
