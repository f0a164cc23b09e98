"""Link stiffness: pressure model (eq. 18), PRB spring (eq. 2), speed schedule (eq. 88).

Eq. (18) is the paper's fit of the measured lateral link stiffness K_L [N/m] against the vacuum
pressure difference p [Pa]; it is strictly increasing for p ≥ 0, from K_L(0) ≈ 165.5 N/m, so it is
inverted numerically (safeguarded Newton iteration, vectorised).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vsl import _kernels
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


def _dk_dp(p: NDArray[np.float64]) -> NDArray[np.float64]:
    return _B * _b * np.exp(_b * p) + _C * _c * np.exp(-_c * p)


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
    if np.any(k < k_lo) or np.any(k > k_hi):
        raise InvalidParameter(
            "k_link_n_per_m",
            f"k_link_n_per_m must be within eq. (18)'s range [{k_lo:.1f}, {k_hi:.1f}] N/m for "
            f"0..{p_max:.0f} Pa, got {float(np.min(k)):.6g}..{float(np.max(k)):.6g}")
    # start from a table of eq. (18), then safeguarded Newton: 2-4 iterations to 1e-9 Pa
    p_grid = np.linspace(0.0, p_max, 257)
    k_grid = _kernels.link_stiffness.py_func(p_grid)
    idx = np.clip(np.searchsorted(k_grid, k), 1, p_grid.size - 1)
    lo, hi = p_grid[idx - 1], p_grid[idx]
    p = np.interp(k, k_grid, p_grid)
    for _ in range(60):
        f = _kernels.link_stiffness.py_func(p) - k
        lo = np.where(f < 0, p, lo)
        hi = np.where(f >= 0, p, hi)
        step = p - f / _dk_dp(p)
        inside = (step >= lo) & (step <= hi)
        p_new = np.where(inside, step, 0.5 * (lo + hi))
        if np.all(np.abs(p_new - p) <= 1e-9 * (1.0 + p_max)):
            p = p_new
            break
        p = p_new
    return float(p) if p.ndim == 0 else p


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
