"""A proposal's specs: the base spec with the trial's parameters, and its paired impact."""

from __future__ import annotations

from typing import Any

from pydantic import ValidationError

from vsl.params import RigParams
from vsl_lab.errors import Invalid
from vsl_lab.services.campaigns.spec import SPEC, CampaignSpec, with_params
from vsl_lab.specs import ImpactSpec, MotionSpec

ARM_LENGTH_M = RigParams().total_length_m
"""Joint axis to the tip (Table 1): the paired impact strikes at v_max_rad_s × this [m/s]."""
PAIRED_PREFIX = "paired."
"""The path prefix of a paired impact's field in a refusal."""


def paired_impact(motion: MotionSpec, base: ImpactSpec) -> ImpactSpec:
    """The impact that measures ``motion``'s collision: ``base`` at the motion's stiffness
    (scheduled: VSL between its K_min and K_max, whose cruise stiffness is K_min, eq. 88;
    constant: CSL, which holds K_max, set to K), its controller and gains, and its cruise tip
    speed ``v_max_rad_s × ARM_LENGTH_M``. A speed the rig cannot strike at is a 422 naming
    ``paired.impact_speed_m_s``."""
    scheduled = motion.stiffness_mode == "scheduled"
    fields: dict[str, Any] = {
        **base.model_dump(), "link_mode": "VSL" if scheduled else "CSL",
        "k_min_n_per_m": motion.k_min_n_per_m if scheduled else base.k_min_n_per_m,
        "k_max_n_per_m": motion.k_max_n_per_m if scheduled else motion.k_constant_n_per_m,
        "controller": motion.controller, "gains": motion.gains.model_dump(),
        "impact_speed_m_s": motion.v_max_rad_s * ARM_LENGTH_M}
    try:
        return ImpactSpec.model_validate(fields)
    except ValidationError as exc:
        error = exc.errors()[0]
        field = ".".join(str(p) for p in error["loc"])
        message = f"the paired impact's {field} = {error.get('input')!r}: {error['msg']}"
        raise Invalid(message, [{"path": PAIRED_PREFIX + field, "message": message}]) from exc


def specs_for(spec: CampaignSpec, params: dict[str, Any]) -> list[MotionSpec | ImpactSpec]:
    """The trial's specs: the base with ``params``, then (if asked) its paired impact; a value
    the spec refuses is a 422 naming the field."""
    try:
        main = SPEC.validate_python(with_params(spec.base.model_dump(), params))
    except ValidationError as exc:
        error = exc.errors()[0]
        field = ".".join(str(p) for p in error["loc"][1:] or error["loc"])
        message = f"{field} = {error.get('input')!r}: {error['msg']}"
        raise Invalid(message, [{"path": field, "message": message}]) from exc
    if spec.paired_impact is None or not isinstance(main, MotionSpec):
        return [main]
    return [main, paired_impact(main, spec.paired_impact)]
