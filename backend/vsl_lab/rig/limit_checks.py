"""A rig's own limits checked on every field of every kind of spec: the one definition the
server (before anything is queued) and the device side (before a start) both apply.

A field is judged by its name, so that a field added to any kind is checked without being
listed: every link stiffness (``*_n_per_m``, a number or a list of numbers) must lie in the
rig's range, and an impact speed (``impact_speed_m_s``) within the rig's maximum.
"""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel

from vsl_lab.rig.base import RigLimits

STIFFNESS_SUFFIX = "_n_per_m"
"""Spec fields that name a link stiffness [N/m] end so (``k_min_n_per_m``,
``stiffness_levels_n_per_m``)."""


def limit_errors(spec: BaseModel, limits: RigLimits, prefix: str = "") -> list[dict[str, str]]:
    """Every field of ``spec`` outside ``limits``: ``[{"path", "message"}]`` (empty: none)."""
    errors: list[dict[str, str]] = []
    lo, hi = limits.k_min_n_per_m, limits.k_max_n_per_m
    for name in type(spec).model_fields:
        value: Any = getattr(spec, name)
        if name.endswith(STIFFNESS_SUFFIX):
            values = list(enumerate(value)) if isinstance(value, list | tuple) else [(None, value)]
            for i, k in values:
                if isinstance(k, int | float) and not lo <= k <= hi:
                    path, label = (name, name) if i is None else (f"{name}.{i}", f"{name}[{i}]")
                    errors.append({"path": f"{prefix}{path}", "message": (
                        f"{label} must be within the rig's range [{lo:g}, {hi:g}] N/m, "
                        f"got {k:g}")})
        elif name == "impact_speed_m_s" and value > limits.max_impact_speed_m_s:
            errors.append({"path": f"{prefix}{name}", "message": (
                f"impact_speed_m_s must be ≤ {limits.max_impact_speed_m_s:g} m/s on this rig, "
                f"got {value:g}")})
    return errors
