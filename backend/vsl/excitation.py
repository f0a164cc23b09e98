"""Excitation references for identifying the rig (beyond the paper).

An :class:`Excitation` replaces the rest-to-rest plan of a :class:`vsl.sim.MotionExperiment`:
at each of its constant link stiffnesses the hub follows a windowed multisine about its current
angle (log-spaced tones with amplitudes ∝ 1/f, Schroeder phases for a low crest factor) and then
the rest-to-rest moves, separated by holds in which the link settles and the regulator reaches
the next stiffness. Inertia shows in the accelerations, Coulomb and viscous friction in the
torque at low and high speed, the link mode and its damping in the tip deflection.

Every piece respects the experiment's VC, AC and JC: the multisine is scaled so that its
speed, acceleration and jerk (in closed form) stay within them, and the moves are the
jerk-limited plans of :mod:`vsl.planning`. The window sin⁴(πt/T) makes position, speed,
acceleration and jerk vanish at both ends, so the reference is continuous up to the
acceleration everywhere (the jerk is bounded, as the planner's is).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vsl._validate import (
    InvalidParameter,
    check_finite,
    check_in_range,
    check_positive,
    finite_array,
)
from vsl.planning import plan_rest_to_rest

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Excitation:
    """An identification reference (see the module doc); defaults excite the paper's rig."""

    stiffness_levels_n_per_m: tuple[float, ...] = (600.0, 3900.0)
    """Link stiffness of each segment [N/m], held constant through it (the regulator is
    commanded by eq. 18 inverted; values below K_L(0 Pa) ≈ 165.5 N/m are clipped to it)."""
    multisine_s: float = 4.0
    """Duration of the multisine at each stiffness [s]."""
    f_min_hz: float = 0.5
    """Lowest tone [Hz]."""
    f_max_hz: float = 8.0
    """Highest tone [Hz] (the softest link's mode is ≈ 7 Hz)."""
    tones: int = 8
    """Number of tones, log-spaced from f_min to f_max."""
    amplitude_max_rad: float = 0.5
    """Largest excursion of the multisine from its centre [rad]."""
    moves_rad: tuple[float, ...] = (1.0, -1.0)
    """Rest-to-rest moves after the multisine at each stiffness [rad] (planned with VC/AC/JC)."""
    rest_s: float = 0.5
    """Hold before each segment and after each move [s]."""

    def __post_init__(self) -> None:
        levels = self.stiffness_levels_n_per_m
        if not isinstance(levels, tuple) or not 1 <= len(levels) <= 8:
            raise InvalidParameter("stiffness_levels_n_per_m",
                                   "stiffness_levels_n_per_m must be a tuple of 1 to 8 values")
        for k in levels:
            check_positive("stiffness_levels_n_per_m", k)
        check_in_range("multisine_s", self.multisine_s, 0.0, 120.0)
        check_positive("f_min_hz", self.f_min_hz)
        check_in_range("f_max_hz", self.f_max_hz, self.f_min_hz, 100.0)
        if not isinstance(self.tones, int) or isinstance(self.tones, bool) \
                or not 1 <= self.tones <= 64:
            raise InvalidParameter("tones", f"tones must be an integer in [1, 64], "
                                   f"got {self.tones!r}")
        check_in_range("amplitude_max_rad", self.amplitude_max_rad, 0.0, math.pi,
                       low_open=True)
        if not isinstance(self.moves_rad, tuple) or len(self.moves_rad) > 16:
            raise InvalidParameter("moves_rad", "moves_rad must be a tuple of at most 16 moves")
        for m in self.moves_rad:
            check_in_range("moves_rad", m, -2 * math.pi, 2 * math.pi)
        check_in_range("rest_s", self.rest_s, 0.0, 60.0)

    @property
    def frequencies_hz(self) -> FloatArray:
        """The multisine's tones [Hz]."""
        if self.tones == 1:
            return np.array([self.f_min_hz])
        return np.geomspace(self.f_min_hz, self.f_max_hz, self.tones)


def multisine(t: ArrayLike, duration_s: float, freqs_hz: ArrayLike,
              amplitudes: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """sin⁴(πt/T) · Σ a_k sin(2π f_k t + φ_k) and its first three derivatives, in closed form.

    φ_k are Schroeder's phases −π k(k−1)/N. Outside [0, T] all four are 0.
    """
    tt = finite_array("t", t)
    f = np.asarray(freqs_hz, dtype=float)
    a = np.asarray(amplitudes, dtype=float)
    n = f.size
    phase = -np.pi * np.arange(n) * (np.arange(n) - 1) / n
    w_k = 2 * np.pi * f
    arg = np.multiply.outer(tt, w_k) + phase
    sn, cs = np.sin(arg), np.cos(arg)
    s0 = sn @ a
    s1 = cs @ (a * w_k)
    s2 = -(sn @ (a * w_k**2))
    s3 = -(cs @ (a * w_k**3))
    nu = math.pi / duration_s
    u, c = np.sin(nu * tt), np.cos(nu * tt)
    w0 = u**4
    w1 = 4 * u**3 * c * nu
    w2 = (12 * u**2 * c**2 - 4 * u**4) * nu**2
    w3 = (24 * u * c**3 - 40 * u**3 * c) * nu**3
    inside = (tt >= 0) & (tt <= duration_s)
    q0 = w0 * s0
    q1 = w1 * s0 + w0 * s1
    q2 = w2 * s0 + 2 * w1 * s1 + w0 * s2
    q3 = w3 * s0 + 3 * w2 * s1 + 3 * w1 * s2 + w0 * s3
    return tuple(np.where(inside, q, 0.0) for q in (q0, q1, q2, q3))  # type: ignore[return-value]


@dataclass(frozen=True)
class ExcitationProfile:
    """An excitation sampled at the control rate: the reference and the stiffness targets."""

    sample_rate_hz: float
    position_rad: FloatArray
    velocity_rad_s: FloatArray
    acceleration_rad_s2: FloatArray
    stiffness_n_per_m: FloatArray
    """Target link stiffness of each sample [N/m]."""
    multisine_amplitude: float
    """Scale of the multisine Σ (its peak excursion is ≤ amplitude_max_rad) [rad]."""

    @property
    def duration_s(self) -> float:
        """Time of the last sample [s]."""
        return (self.position_rad.size - 1) / self.sample_rate_hz

    def sample(self, t: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """Position, velocity, acceleration and (numerical) jerk at times ``t`` [s],
        interpolated linearly between samples."""
        tt = finite_array("t", t)
        grid = np.arange(self.position_rad.size) / self.sample_rate_hz
        jerk = np.gradient(self.acceleration_rad_s2, 1.0 / self.sample_rate_hz)
        return tuple(np.interp(tt, grid, x) for x in (  # type: ignore[return-value]
            self.position_rad, self.velocity_rad_s, self.acceleration_rad_s2, jerk))


def _multisine_scale(exc: Excitation, v_max: float, a_max: float, j_max: float) -> float:
    """The largest factor on a_k ∝ 1/f_k that keeps the multisine within the limits (its
    peaks found on a grid of 200 points per period of the highest tone, in blocks)."""
    f = exc.frequencies_hz
    shape = 1.0 / f
    t = np.linspace(0.0, exc.multisine_s, max(4001, int(exc.multisine_s * f[-1] * 200)))
    peaks = [0.0, 0.0, 0.0, 0.0]
    for start in range(0, t.size, 20_000):
        block = multisine(t[start:start + 20_000], exc.multisine_s, f, shape)
        peaks = [max(p, float(np.max(np.abs(x)))) for p, x in zip(peaks, block, strict=True)]
    limits = [exc.amplitude_max_rad, v_max, a_max, j_max]
    # 0.98: the dense grid can miss a peak between its points by a little
    return 0.98 * min(lim / p for lim, p in zip(limits, peaks, strict=True) if p > 0)


def excitation_duration_s(exc: Excitation, v_max: float, a_max: float, j_max: float,
                          rate_hz: float, settle_s: float = 0.0) -> float:
    """:attr:`ExcitationProfile.duration_s` of :func:`excitation_profile` for the same
    arguments, without sampling the multisine (cheap: for size checks)."""
    n = 0
    for _ in exc.stiffness_levels_n_per_m:
        n += round(exc.rest_s * rate_hz)
        if exc.multisine_s > 0:
            n += math.ceil(exc.multisine_s * rate_hz) + round(exc.rest_s * rate_hz)
        for move in exc.moves_rad:
            traj = plan_rest_to_rest(move, v_max, a_max, j_max)
            n += math.ceil(traj.duration_s * rate_hz) + round(exc.rest_s * rate_hz)
    n += round(max(settle_s, 1.0 / rate_hz) * rate_hz)
    return (n - 1) / rate_hz


def excitation_profile(exc: Excitation, v_max: float, a_max: float, j_max: float,
                       rate_hz: float, settle_s: float = 0.0) -> ExcitationProfile:
    """Sample ``exc`` at ``rate_hz`` within VC ``v_max``, AC ``a_max`` and JC ``j_max``,
    followed by ``settle_s`` at rest."""
    for name, value in (("v_max", v_max), ("a_max", a_max), ("j_max", j_max),
                        ("rate_hz", rate_hz)):
        check_positive(name, value)
    check_finite("settle_s", settle_s)
    dt = 1.0 / rate_hz
    scale = _multisine_scale(exc, v_max, a_max, j_max) if exc.multisine_s > 0 else 0.0
    amps = scale / exc.frequencies_hz
    pos: list[FloatArray] = []
    vel: list[FloatArray] = []
    acc: list[FloatArray] = []
    stiff: list[FloatArray] = []
    q = 0.0

    def hold(seconds: float, k: float) -> None:
        n = round(seconds * rate_hz)
        if n > 0:
            pos.append(np.full(n, q))
            vel.append(np.zeros(n))
            acc.append(np.zeros(n))
            stiff.append(np.full(n, k))

    for k in exc.stiffness_levels_n_per_m:
        hold(exc.rest_s, k)
        if exc.multisine_s > 0:
            n = math.ceil(exc.multisine_s * rate_hz)
            t = np.arange(n) * dt
            p, v, a, _ = multisine(t, exc.multisine_s, exc.frequencies_hz, amps)
            pos.append(q + p)
            vel.append(v)
            acc.append(a)
            stiff.append(np.full(n, k))
            hold(exc.rest_s, k)
        for move in exc.moves_rad:
            traj = plan_rest_to_rest(move, v_max, a_max, j_max, start_rad=q)
            n = math.ceil(traj.duration_s * rate_hz)
            p, v, a, _ = traj.sample(np.arange(n) * dt)
            pos.append(p)
            vel.append(v)
            acc.append(a)
            stiff.append(np.full(n, k))
            q += move
            hold(exc.rest_s, k)
    last_k = exc.stiffness_levels_n_per_m[-1]
    hold(max(settle_s, dt), last_k)
    return ExcitationProfile(rate_hz, np.concatenate(pos), np.concatenate(vel),
                             np.concatenate(acc), np.concatenate(stiff), scale)
