"""Where each fitted parameter of :func:`vsl.identify.identify` lives, starts, steps and is
bounded."""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import fields, replace
from typing import Any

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
