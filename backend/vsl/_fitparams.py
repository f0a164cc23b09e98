"""Where each fitted parameter of :func:`vsl.identify.identify` lives, starts, steps and is
bounded."""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import fields, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from vsl._validate import InvalidParameter
from vsl.identification import SENSOR_FIELDS
from vsl.imperfections import Imperfections
from vsl.params import RigParams

ZERO_SCALES = {
    "coulomb_friction_nm": 0.01, "viscous_friction_nms_per_rad": 0.005,
    "link_damping_nms_per_rad": 0.005, "disturbance_torque_nm": 0.01,
    "payload_inertia_kg_m2": 1e-5, "link_mass_kg": 0.05, "link_inertia_kg_m2": 1e-5,
    "hub_radius_m": 0.05, "pressure_lag_s": 0.02,
}
"""Step scale of a parameter whose starting value is 0 (its relative scale is undefined)."""


def with_values(names: Sequence[str], theta: Iterable[float], params: RigParams,
                imperfections: Imperfections) -> tuple[RigParams, Imperfections]:
    """``params`` and ``imperfections`` with each of ``names`` set to its value in ``theta``
    (raises :class:`InvalidParameter` if a value is not valid for its field)."""
    pv: dict[str, Any] = {}
    iv: dict[str, Any] = {}
    for name, value in zip(names, theta, strict=True):
        (pv if owner(name) == "params" else iv)[name] = float(value)
    return replace(params, **pv), replace(imperfections, **iv)


def owner(name: str) -> str:
    if name in {f.name for f in fields(RigParams)}:
        return "params"
    if name in {f.name for f in fields(Imperfections)}:
        return "imperfections"
    known = sorted({f.name for f in fields(RigParams)} | {f.name for f in fields(Imperfections)}
                   - set(SENSOR_FIELDS))
    raise InvalidParameter("fit", f"unknown parameter {name!r}; fit may name any of {known}")



def start_value(name: str, params: RigParams, imperfections: Imperfections) -> float:
    if name == "link_inertia_kg_m2":
        return params.link_inertia
    obj: Any = params if owner(name) == "params" else imperfections
    kind = str({f.name: f.type for f in fields(obj)}[name])
    if "float" not in kind:
        raise InvalidParameter("fit", f"{name} is not a continuous parameter ({kind}); "
                               "it cannot be fitted")
    return float(getattr(obj, name))


def bounds(name: str) -> tuple[float, float]:
    if name == "prb_gamma":
        return 1e-3, 1.0
    if name == "disturbance_torque_nm":
        return -math.inf, math.inf
    if name in ("link_mass_kg", "payload_inertia_kg_m2", "link_damping_nms_per_rad",
                "hub_radius_m", "link_inertia_kg_m2", "coulomb_friction_nm",
                "viscous_friction_nms_per_rad", "pressure_lag_s"):
        return 0.0, math.inf
    return 1e-9, math.inf  # strictly positive fields


def relative_stage(residuals: Callable[[NDArray[np.float64]], NDArray[np.float64]],
                   theta: NDArray[np.float64], free: list[int], scale: NDArray[np.float64],
                   lo: NDArray[np.float64], hi: NDArray[np.float64], max_evaluations: int, *,
                   jacobian: Callable[[NDArray[np.float64]], NDArray[np.float64]] | None = None,
                   tol: float = 1e-10, diff_step: float | None = None,
                   ) -> tuple[NDArray[np.float64], Any]:
    """One ``least_squares`` stage over ``theta[free]`` in steps relative to ``scale``, within
    [lo, hi]; ``residuals`` and ``jacobian`` take the whole parameter vector. Returns the new
    vector and scipy's result."""
    from scipy.optimize import least_squares  # here: 0.2 s to import, for every process

    base = theta.copy()

    def at(x: NDArray[np.float64]) -> NDArray[np.float64]:
        th = base.copy()
        th[free] = base[free] + scale[free] * x
        return th

    jac: Any = "2-point" if jacobian is None else (lambda x: jacobian(at(x)))
    result = least_squares(lambda x: residuals(at(x)), np.zeros(len(free)), jac=jac,
                           bounds=((lo[free] - base[free]) / scale[free],
                                   (hi[free] - base[free]) / scale[free]),
                           method="trf", diff_step=diff_step, x_scale=1.0,
                           max_nfev=max_evaluations, xtol=tol, ftol=tol, gtol=tol)
    return at(result.x), result
