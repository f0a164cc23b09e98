"""Eq. (18) inverted as ``vsl.stiffness.pressure_from_link_stiffness`` did before its compiled
iteration (issue 20 item 8), verbatim: the reference its results are compared with, bit for bit."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vsl import _kernels
from vsl._validate import InvalidParameter, check_positive, finite_array
from vsl.params import RigParams
from vsl.stiffness import link_stiffness_from_pressure

_B, _b, _C, _c = 2982.4, 2.87e-6, 3081.2, 2.85e-4


def _dk_dp(p: NDArray[np.float64]) -> NDArray[np.float64]:
    return _B * _b * np.exp(_b * p) + _C * _c * np.exp(-_c * p)


def old_pressure_from_link_stiffness(
    k_link_n_per_m: ArrayLike, pressure_max_pa: float | None = None
) -> NDArray[np.float64] | float:
    """The old vectorised Newton iteration: every target iterates until all have converged."""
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
