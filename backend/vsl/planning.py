"""Time-optimal jerk-limited rest-to-rest trajectories (paper §3.4.2, eqs. 63–86).

The optimal control is bang-bang in jerk (eq. 71). A move of length D > 0 with limits VC, AC, JC
accelerates to a peak speed v_p ≤ VC, cruises, and decelerates symmetrically. The acceleration
phase has two jerk ramps of length T_j and a plateau T_a:

    v_p ≤ AC²/JC:  T_j = √(v_p/JC), T_a = 0          (AC not reached)
    v_p > AC²/JC:  T_j = AC/JC,     T_a = v_p/AC − AC/JC

and covers v_p·(2T_j + T_a)/2. VC is reached when D ≥ VC·(2T_j + T_a) at v_p = VC; otherwise
v_p solves D = v_p (2T_j + T_a). This gives the paper's four canonical profiles (1: neither limit
reached, eqs. 72–74; 2: only AC, eqs. 75–78; 3: only VC, eqs. 79–82; 4: both, eqs. 83–86) in one
closed form that is continuous across their boundaries. A limit counts as *reached* when the
profile attains it (to a relative 1e-9), so the paper's own example VC = AC = JC = 1, which lies on
the boundary √(VC·JC) = AC, is profile 4 with an acceleration plateau of zero length; its
duration, π + 2 s for 180°, is the same either way.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vsl._jit import njit
from vsl._validate import InvalidParameter, check_finite, check_positive, finite_array

FloatArray = NDArray[np.float64]
_REACHED_RTOL = 1e-9


class Profile(IntEnum):
    """The four canonical profiles of §3.4.2 (values are the paper's numbering)."""

    NONE_REACHED = 1
    """Neither VC nor AC reached (eqs. 72–74)."""
    ACC_REACHED = 2
    """Only AC reached (eqs. 75–78)."""
    VEL_REACHED = 3
    """Only VC reached (eqs. 79–82)."""
    BOTH_REACHED = 4
    """Both VC and AC reached (eqs. 83–86)."""


_PROFILES = {p.value: p for p in Profile}


def _check_limits(v_max: ArrayLike, a_max: ArrayLike, j_max: ArrayLike) -> tuple[FloatArray, ...]:
    out = []
    for name, value in (("v_max", v_max), ("a_max", a_max), ("j_max", j_max)):
        arr = np.asarray(value, dtype=np.float64) if not isinstance(value, str) else None
        if arr is None or not np.all(np.isfinite(arr)):
            raise InvalidParameter(name, f"{name} must be finite, got {value!r}")
        if np.any(arr <= 0):
            raise InvalidParameter(name, f"{name} must be > 0, got {value!r}")
        out.append(arr)
    return tuple(out)


@njit
def _plan(distance, v, a, j):
    """T_j, T_a, T_v, peak speed and profile number (1–4) for one move (the module's closed
    form; the single and the batch API both call this)."""
    d = abs(distance)
    if d == 0.0:
        return 0.0, 0.0, 0.0, 0.0, 1
    # acceleration phase that reaches VC
    if v * j <= a * a:
        tj_v, ta_v = np.sqrt(v / j), 0.0
    else:
        tj_v, ta_v = a / j, v / a - a / j
    d_reach_v = v * (2.0 * tj_v + ta_v)
    if d >= d_reach_v:  # VC reached: cruise
        vp, tj, ta, tv = v, tj_v, ta_v, (d - d_reach_v) / v
    else:  # VC not reached: the peak speed solves D = v_p (2 T_j + T_a)
        tv = 0.0
        if d <= 2.0 * a**3 / (j * j):
            vp = np.cbrt(d * d * j / 4.0)  # eq. (74): T = 4 (D/2JC)^(1/3)
        else:
            vp = 0.5 * a * (-a / j + np.sqrt((a / j) ** 2 + 4.0 * d / a))
        if vp * j <= a * a:
            tj, ta = np.sqrt(vp / j), 0.0
        else:
            tj, ta = a / j, max(vp / a - a / j, 0.0)
    vel = vp >= v * (1.0 - _REACHED_RTOL)
    acc = j * tj >= a * (1.0 - _REACHED_RTOL)
    kind = (4 if acc else 3) if vel else (2 if acc else 1)
    return tj, ta, tv, vp, kind


@njit
def _plan_many(d, v, a, j, duration, kind):
    for i in range(d.shape[0]):
        tj, ta, tv, _, k = _plan(d[i], v[i], a[i], j[i])
        duration[i] = 4.0 * tj + 2.0 * ta + tv
        kind[i] = k


def plan_durations(
    distance_rad: ArrayLike, v_max: ArrayLike, a_max: ArrayLike, j_max: ArrayLike
) -> tuple[FloatArray, NDArray[np.int64]]:
    """Batch form: durations [s] and profile numbers (1–4) of many rest-to-rest moves.

    All arguments broadcast against each other; the loop over the elements is compiled.
    """
    d = finite_array("distance_rad", distance_rad)
    v, a, j = _check_limits(v_max, a_max, j_max)
    d, v, a, j = np.broadcast_arrays(d, v, a, j)
    shape = d.shape
    flat = [np.ascontiguousarray(x, dtype=np.float64).ravel() for x in (d, v, a, j)]
    duration = np.empty(flat[0].shape[0])
    kind = np.empty(flat[0].shape[0], dtype=np.int64)
    try:
        _plan_many(*flat, duration, kind)
    except ZeroDivisionError:
        duration[:] = np.nan
    if not np.all(np.isfinite(duration)):
        i = int(np.argmin(np.isfinite(duration)))
        raise _too_small(*(float(x[i]) for x in flat))
    return duration.reshape(shape), kind.reshape(shape)


def _too_small(d: float, v: float, a: float, j: float) -> InvalidParameter:
    return InvalidParameter("j_max", (
        f"the limits v_max = {v:g}, a_max = {a:g}, j_max = {j:g} are too small to plan a move "
        f"of {d:g} rad in floating point; use larger limits"))


@dataclass(frozen=True)
class Trajectory:
    """A jerk-limited rest-to-rest trajectory: seven phases of constant jerk.

    ``phase_durations_s`` are the seven phase lengths (T_j, T_a, T_j, T_v, T_j, T_a, T_j) and
    ``phase_jerks`` their jerks; ``switching_times_s`` are the eight time points bounding them.
    """

    start_rad: float
    distance_rad: float
    v_max: float
    a_max: float
    j_max: float
    profile: Profile
    phase_durations_s: tuple[float, ...]
    phase_jerks: tuple[float, ...]
    peak_velocity_rad_s: float
    peak_acceleration_rad_s2: float

    @property
    def duration_s(self) -> float:
        """Total duration T [s]."""
        return float(sum(self.phase_durations_s))

    @property
    def switching_times_s(self) -> FloatArray:
        """Time points [s] where the jerk switches, from 0 to T (eight values)."""
        return np.concatenate([[0.0], np.cumsum(self.phase_durations_s)])

    @property
    def reached_velocity_limit(self) -> bool:
        return self.profile in (Profile.VEL_REACHED, Profile.BOTH_REACHED)

    @property
    def reached_acceleration_limit(self) -> bool:
        return self.profile in (Profile.ACC_REACHED, Profile.BOTH_REACHED)

    def _phase_start_states(self) -> FloatArray:
        states = np.zeros((8, 3))
        states[0, 0] = self.start_rad
        for i, (dt, jerk) in enumerate(zip(self.phase_durations_s, self.phase_jerks, strict=True)):
            p, v, a = states[i]
            states[i + 1] = (
                p + v * dt + a * dt * dt / 2 + jerk * dt**3 / 6,
                v + a * dt + jerk * dt * dt / 2,
                a + jerk * dt,
            )
        return states

    def sample(self, t: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """Position [rad], velocity [rad/s], acceleration [rad/s²] and jerk [rad/s³] at times t [s].

        Vectorised over ``t``; exact at the ends: before 0 the start, after T the target, at rest.
        """
        tt = finite_array("t", t)
        times = self.switching_times_s
        states = self._phase_start_states()
        jerks = np.asarray(self.phase_jerks)
        if tt.ndim == 1 and tt.size > 1 and bool(np.all(tt[1:] >= tt[:-1])):
            return self._sample_sorted(tt, times, states, jerks)
        inside = (tt > 0) & (tt < times[-1])
        idx = np.clip(np.searchsorted(times, tt, side="right") - 1, 0, 6)
        tau = np.where(inside, tt - times[idx], 0.0)
        p0, v0, a0 = states[idx, 0], states[idx, 1], states[idx, 2]
        jk = np.where(inside, jerks[idx], 0.0)
        pos = p0 + v0 * tau + a0 * tau**2 / 2 + jk * tau**3 / 6
        vel = v0 + a0 * tau + jk * tau**2 / 2
        acc = a0 + jk * tau
        end = self.start_rad + self.distance_rad
        after = tt >= times[-1]
        pos = np.where(after, end, np.where(tt <= 0, self.start_rad, pos))
        vel = np.where(inside, vel, 0.0)
        acc = np.where(inside, acc, 0.0)
        return pos, vel, acc, jk

    def _sample_sorted(self, tt: FloatArray, times: FloatArray, states: FloatArray,
                       jerks: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """:meth:`sample` at ascending times (a run's cycles), compiled: the same arithmetic per
        sample as the general path, bit for bit (``_sample_ascending``)."""
        pos, vel = np.empty_like(tt), np.empty_like(tt)
        acc, jk = np.empty_like(tt), np.empty_like(tt)
        _sample_ascending(tt, times, states, jerks, float(self.start_rad),
                          float(self.start_rad + self.distance_rad), pos, vel, acc, jk)
        return pos, vel, acc, jk


@njit
def _sample_ascending(tt, times, states, jerks, start, end, pos, vel, acc, jk):
    """Position, velocity, acceleration and jerk at the ascending times ``tt`` into the four
    output arrays: before 0 the start, from T on the end, at rest; inside, the polynomials of
    the phase k whose last switching time ``times[k]`` ≤ t (as ``np.searchsorted(times, t,
    side="right") - 1``), in the order numpy evaluates them in the general path (``tau**3``
    is numpy's ``pow``, ``tau**2`` its square; a phase without jerk skips the ``pow``)."""
    t_end = times[7]
    k = 0
    for i in range(tt.shape[0]):
        t = tt[i]
        if t <= 0.0 or t >= t_end:  # (at t = 0 = T the end, as in the general path)
            pos[i] = end if t >= t_end else start
            vel[i], acc[i], jk[i] = 0.0, 0.0, 0.0
            continue
        while k < 6 and t >= times[k + 1]:
            k += 1
        tau = t - times[k]
        p0, v0, a0, j = states[k, 0], states[k, 1], states[k, 2], jerks[k]
        cube = math.pow(tau, 3.0) if j != 0.0 else 0.0  # (0 × a finite τ³ ≥ 0 is 0 × 0)
        pos[i] = p0 + v0 * tau + a0 * (tau * tau) / 2 + j * cube / 6
        vel[i] = v0 + a0 * tau + j * (tau * tau) / 2
        acc[i] = a0 + j * tau
        jk[i] = j


def plan_rest_to_rest(
    distance_rad: float,
    v_max: float,
    a_max: float,
    j_max: float,
    start_rad: float = 0.0,
) -> Trajectory:
    """Plan the time-optimal rest-to-rest move of ``distance_rad`` (any sign, zero allowed).

    Parameters
    ----------
    distance_rad : float
        Signed move length q_d [rad]; negative moves mirror positive ones.
    v_max, a_max, j_max : float
        VC [rad/s], AC [rad/s²], JC [rad/s³]; finite and > 0.
    start_rad : float
        Position at t = 0 [rad].
    """
    d = check_finite("distance_rad", distance_rad)
    check_finite("start_rad", start_rad)
    v = check_positive("v_max", v_max)
    a = check_positive("a_max", a_max)
    j = check_positive("j_max", j_max)
    try:
        tj, ta, tv, vp, number = _plan(d, v, a, j)
    except ZeroDivisionError:  # squares of subnormal limits underflow to 0
        raise _too_small(d, v, a, j) from None
    if not math.isfinite(tj + ta + tv + vp):
        raise _too_small(d, v, a, j)
    kind = _PROFILES[number]
    s = 1.0 if d >= 0 else -1.0
    return Trajectory(
        start_rad=float(start_rad),
        distance_rad=d,
        v_max=v,
        a_max=a,
        j_max=j,
        profile=kind,
        phase_durations_s=(tj, ta, tj, tv, tj, ta, tj),
        phase_jerks=(s * j, 0.0, -s * j, 0.0, -s * j, 0.0, s * j),
        peak_velocity_rad_s=vp,
        peak_acceleration_rad_s2=j * tj,
    )
