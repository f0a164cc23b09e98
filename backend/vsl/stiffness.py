"""Link stiffness: pressure model (eq. 18), PRB spring (eq. 2), speed schedule (eq. 88).

Eq. (18) is the paper's fit of the measured lateral link stiffness K_L [N/m] against the vacuum
pressure difference p [Pa]; it is strictly increasing for p ≥ 0, from K_L(0) ≈ 165.5 N/m, so it is
inverted numerically: a safeguarded Newton iteration from a table of eq. (18), compiled (a motion
run inverts it once per control cycle of its stiffness schedule).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vsl import _kernels
from vsl._jit import njit
from vsl._validate import InvalidParameter, check_positive, finite_array
from vsl.params import RigParams

# eq. (18) coefficients, K_L = A + B exp(b p) − C exp(−c p), for the derivative below
_B, _b, _C, _c = 2982.4, 2.87e-6, 3081.2, 2.85e-4


def link_stiffness_from_pressure(pressure_pa: ArrayLike) -> NDArray[np.float64] | float:
    """Lateral link stiffness K_L [N/m] at vacuum pressure difference ``pressure_pa`` [Pa] (eq. 18).

    Accepts scalars or arrays (p ≥ 0); returns the same shape.
    """
    p = finite_array("pressure_pa", pressure_pa)
    if np.any(p < 0):
        raise InvalidParameter(
            "pressure_pa", f"pressure_pa must be ≥ 0 Pa, got min {float(np.min(p))}")
    k = np.asarray(_kernels.link_stiffness.py_func(p))  # eq. (18)
    return float(k) if k.ndim == 0 else k


_TABLE_POINTS = 257
"""Nodes of the table of eq. (18) on [0, p_max] that brackets each target and starts Newton."""


@njit
def _dk_dp(p):
    """dK_L/dp [N/(m·Pa)], the slope of eq. (18)."""
    return _B * _b * np.exp(_b * p) + _C * _c * np.exp(-_c * p)


@njit
def _table_start(x, k_grid, p_grid):
    """Where the table's linear interpolation puts the pressure of target ``x``, as
    ``np.interp(x, k_grid, p_grid)`` computes it (nodes returned as they are)."""
    n = k_grid.shape[0]
    j = np.searchsorted(k_grid, x, side="right") - 1  # k_grid[j] <= x < k_grid[j + 1]
    if j < 0:
        return p_grid[0]
    if j >= n - 1 or k_grid[j] == x:
        return p_grid[min(j, n - 1)]
    slope = (p_grid[j + 1] - p_grid[j]) / (k_grid[j + 1] - k_grid[j])
    p = slope * (x - k_grid[j]) + p_grid[j]
    if np.isnan(p):
        p = slope * (x - k_grid[j + 1]) + p_grid[j + 1]
    return p


@njit
def _invert_eq18(k, p_max, out):
    """``out[i]``: the pressure in [0, p_max] where eq. (18) gives ``k[i]`` (each target within
    the model's range).

    A table of eq. (18) brackets each root and its linear interpolation starts a Newton
    iteration that bisects whenever a step leaves the bracket. Every target takes as many
    iterations as the slowest needs to make a step below 1e-9 (1 + p_max) Pa (three on the
    schedules of motion runs): the numpy iteration over the whole array that this replaces
    did so, and a schedule stays what it was to the last bit (a closed loop with an encoder
    and friction turns a last-bit change of the pressure into a visible change of its peak
    speed). Runs of equal targets are solved once (a held stiffness costs nothing)."""
    n = _TABLE_POINTS
    step_p = p_max / (n - 1)
    p_grid = np.empty(n)
    k_grid = np.empty(n)
    for j in range(n):  # as np.linspace(0, p_max, n)
        p_grid[j] = j * step_p + 0.0 if j < n - 1 else p_max
        k_grid[j] = _kernels.link_stiffness(p_grid[j])
    first = np.empty(k.shape[0], dtype=np.int64)  # which distinct target each one is
    targets = np.empty(k.shape[0])
    m = 0
    for i in range(k.shape[0]):
        if m == 0 or k[i] != targets[m - 1]:
            targets[m] = k[i]
            m += 1
        first[i] = m - 1
    p = np.empty(m)
    lo = np.empty(m)
    hi = np.empty(m)
    for u in range(m):
        j = min(max(np.searchsorted(k_grid, targets[u]), 1), n - 1)
        lo[u], hi[u] = p_grid[j - 1], p_grid[j]
        p[u] = _table_start(targets[u], k_grid, p_grid)
    tol = 1e-9 * (1.0 + p_max)
    for _ in range(60):
        converged = True
        for u in range(m):
            pu = p[u]
            f = _kernels.link_stiffness(pu) - targets[u]
            if f < 0:
                lo[u] = pu
            if f >= 0:
                hi[u] = pu
            step = pu - f / _dk_dp(pu)
            p_new = step if step >= lo[u] and step <= hi[u] else 0.5 * (lo[u] + hi[u])
            if not abs(p_new - pu) <= tol:
                converged = False
            p[u] = p_new
        if converged:
            break
    for i in range(k.shape[0]):
        out[i] = p[first[i]]


def pressure_from_link_stiffness(
    k_link_n_per_m: ArrayLike, pressure_max_pa: float | None = None
) -> NDArray[np.float64] | float:
    """Invert eq. (18): the pressure [Pa] that gives lateral link stiffness ``k_link_n_per_m``.

    Parameters
    ----------
    k_link_n_per_m : array_like
        Target stiffness [N/m]; must lie in [K_L(0), K_L(pressure_max_pa)].
    pressure_max_pa : float, optional
        Upper end of the regulator's range [Pa]; default ``RigParams().pressure_max_pa``.

    Raises
    ------
    ValueError
        If a target lies outside the model's range; the message gives the range.
    """
    p_max = RigParams().pressure_max_pa if pressure_max_pa is None else pressure_max_pa
    check_positive("pressure_max_pa", p_max)
    k = finite_array("k_link_n_per_m", k_link_n_per_m)
    k_lo = float(link_stiffness_from_pressure(0.0))
    k_hi = float(link_stiffness_from_pressure(p_max))
    if k.size and (float(np.min(k)) < k_lo or float(np.max(k)) > k_hi):
        raise InvalidParameter(
            "k_link_n_per_m",
            f"k_link_n_per_m must be within eq. (18)'s range [{k_lo:.1f}, {k_hi:.1f}] N/m for "
            f"0..{p_max:.0f} Pa, got {float(np.min(k)):.6g}..{float(np.max(k)):.6g}")
    flat = np.ascontiguousarray(k, dtype=np.float64).reshape(-1)
    p = np.empty_like(flat)
    _invert_eq18(flat, float(p_max), p)
    return float(p[0]) if k.ndim == 0 else p.reshape(k.shape)


def torsional_stiffness(
    k_link_n_per_m: ArrayLike, params: RigParams | None = None
) -> NDArray[np.float64] | float:
    """Stiffness K of each of the four PRB torsion springs [N·m/rad] (eq. 2): K = ¼ K_L γ² L²."""
    params = RigParams() if params is None else params
    k = finite_array("k_link_n_per_m", k_link_n_per_m)
    if np.any(k <= 0):
        raise InvalidParameter(
            "k_link_n_per_m", f"k_link_n_per_m must be > 0 N/m, got min {float(np.min(k))}")
    gl = params.prb_gamma * params.flexible_length_m
    out = 0.25 * k * gl * gl  # eq. (2)
    return float(out) if out.ndim == 0 else out


def scheduled_link_stiffness(
    speed_rad_s: ArrayLike, v_limit_rad_s: float, k_min: float, k_max: float
) -> NDArray[np.float64] | float:
    """Velocity-driven stiffness schedule [N/m] (eq. 88, on |q̇_d|).

    K_L = |q̇_d| (K_min − K_max) / VC + K_max: stiff at rest, soft at the velocity limit VC.
    Speeds beyond VC are clamped to K_min.
    """
    v = finite_array("speed_rad_s", speed_rad_s)
    check_positive("v_limit_rad_s", v_limit_rad_s)
    check_positive("k_min", k_min)
    check_positive("k_max", k_max)
    if k_max < k_min:
        raise InvalidParameter("k_max", f"k_max must be ≥ k_min, got k_max={k_max} < k_min={k_min}")
    ratio = np.minimum(np.abs(v) / v_limit_rad_s, 1.0)
    out = ratio * (k_min - k_max) + k_max  # eq. (88)
    return float(out) if out.ndim == 0 else out
