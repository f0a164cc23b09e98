"""Checks of a spec against the rig's limits and the HIC-derived safety interlock (eq. 62)."""

from __future__ import annotations

from vsl.safety import SafetyModel
from vsl_lab.errors import Invalid
from vsl_lab.rig.base import RigLimits
from vsl_lab.specs import ImpactSpec, MotionSpec, to_core


def velocity_limit_rad_s(hic_max: float, limits: RigLimits) -> float:
    """VC allowed by eq. (62) for HIC_max at the rig's softest stiffness."""
    return SafetyModel().velocity_limit_rad_s(hic_max, limits.k_min_n_per_m)


def check_spec(spec: MotionSpec | ImpactSpec, limits: RigLimits, hic_max: float,
               prefix: str = "") -> None:
    """Raise :class:`Invalid` (422) naming the field if the rig must not run ``spec``."""
    errors: list[dict[str, str]] = []
    lo, hi = limits.k_min_n_per_m, limits.k_max_n_per_m
    for name in ("k_min_n_per_m", "k_max_n_per_m", "k_constant_n_per_m"):
        value = getattr(spec, name, None)
        if value is not None and not lo <= value <= hi:
            errors.append({"path": f"{prefix}{name}",
                           "message": f"{name} must be within the rig's range [{lo:g}, {hi:g}] "
                                      f"N/m, got {value:g}"})
    if isinstance(spec, MotionSpec):
        limit = velocity_limit_rad_s(hic_max, limits)
        if spec.v_max_rad_s > limit:
            errors.append({"path": f"{prefix}v_max_rad_s",
                           "message": f"v_max_rad_s = {spec.v_max_rad_s:g} rad/s exceeds the "
                                      f"HIC-derived limit {limit:.4f} rad/s (eq. 62, HIC_max = "
                                      f"{hic_max:g}, K_min = {lo:g} N/m)"})
    if isinstance(spec, ImpactSpec) and spec.impact_speed_m_s > limits.max_impact_speed_m_s:
        errors.append({"path": f"{prefix}impact_speed_m_s",
                       "message": f"impact_speed_m_s must be ≤ {limits.max_impact_speed_m_s:g} "
                                  f"m/s on this rig, got {spec.impact_speed_m_s:g}"})
    if errors:
        raise Invalid(errors[0]["message"], errors)
    try:
        to_core(spec)
    except Invalid as exc:
        raise Invalid(exc.message, [{"path": f"{prefix}{e['path']}", "message": e["message"]}
                                    for e in exc.errors]) from exc
