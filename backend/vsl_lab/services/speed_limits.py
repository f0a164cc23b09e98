"""The speed limits of a spec (eq. 62) and the model of the rig they are computed on: what the
interlock predicts against (:mod:`vsl_lab.services.interlock_prediction`) and what the rig
supervises at run time (``SpeedLimit``).

Impact tests strike the dummy head on purpose at their planned speed (bounded by the rig's
``max_impact_speed_m_s``); for them the limit is that planned speed plus
``IMPACT_SPEED_ALLOWANCE``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

from vsl import InvalidParameter
from vsl.params import RigParams
from vsl.safety import SafetyModel
from vsl.stiffness import link_stiffness_from_pressure
from vsl.twin import RigModel
from vsl_lab.rig.base import RigLimits, SpeedLimit
from vsl_lab.specs import ExcitationSpec, ImpactSpec, MotionSpec

NOMINAL_PARAMS = RigParams()
"""Table 1's rig, built once (its validation costs more than a spec's cheap checks)."""

IMPACT_SPEED_ALLOWANCE = 0.05
"""An impact test's approach may exceed its planned cruise speed by this fraction [-]."""

DEFAULT_SPEED_MARGIN = 0.05


@dataclass(frozen=True)
class ActiveModel:
    """The model of the rig the interlock predicts with: a calibration's, or the nominal one."""

    calibration_id: int | None = None
    model: RigModel | None = None

    def safety(self) -> SafetyModel:
        """Eq. (59)–(62) for this rig (its calibrated tip masses, or Table 1's)."""
        return SafetyModel.for_rig(self.model.params) if self.model else SafetyModel()

    def velocity_limit_rad_s(self, hic_max: float, k_n_per_m: float) -> float:
        """VC of eq. (62) at ``k_n_per_m``: a calibration can lower it, never raise it above
        the nominal model's (an operator cannot loosen the interlock by activating one)."""
        nominal = SafetyModel().velocity_limit_rad_s(hic_max, k_n_per_m)
        if self.model is None:
            return nominal
        try:
            return min(nominal, self.safety().velocity_limit_rad_s(hic_max, k_n_per_m))
        except InvalidParameter:  # not a physical arm (the interlock's prediction refuses)
            return nominal

    @property
    def params(self) -> RigParams:
        return self.model.params if self.model else NOMINAL_PARAMS

    @property
    def key(self) -> str:
        return json.dumps(self.model.to_dict(), sort_keys=True) if self.model else ""

    @property
    def name(self) -> str:
        if self.model is None:
            return "the rig's nominal model"
        parts = [f"calibration {self.calibration_id}"] if self.calibration_id is not None else []
        if self.model.contacts:
            parts.append("identified contact law(s): " + ", ".join(sorted(self.model.contacts)))
        return f"the rig's calibrated model ({'; '.join(parts)})"


NOMINAL = ActiveModel()
"""The nominal model (Table 1): what every function here predicts with when given no model; a
lab passes its active calibration's (``Lab.models``)."""


def velocity_limit_rad_s(hic_max: float, limits: RigLimits,
                         model: ActiveModel | None = None) -> float:
    """VC allowed by eq. (62) for HIC_max at the rig's softest stiffness."""
    return (model or NOMINAL).velocity_limit_rad_s(hic_max, limits.k_min_n_per_m)


def motion_limit_rad_s(spec: MotionSpec, limits: RigLimits, hic_max: float,
                       model: ActiveModel | None = None) -> float:
    """VC of eq. (62) at the stiffness the link has when the spec moves fastest: its constant
    stiffness, or (scheduled, eq. 88) its K_min, never below the rig's K_min nor what eq. (18)
    can reach at 0 Pa. A stiffer link is allowed less speed than the rig's headline limit."""
    if isinstance(spec, ExcitationSpec):  # its stiffest level: the strictest limit
        k = max(spec.stiffness_levels_n_per_m)
    elif spec.stiffness_mode == "constant":
        k = spec.k_constant_n_per_m
    else:
        k = max(spec.k_min_n_per_m, limits.k_min_n_per_m,
                float(link_stiffness_from_pressure(0.0)))
    return (model or NOMINAL).velocity_limit_rad_s(hic_max, k)


def speed_limit_for(spec: MotionSpec | ImpactSpec, limits: RigLimits, hic_max: float,
                    margin: float = DEFAULT_SPEED_MARGIN,
                    params: RigParams | None = None,
                    model: ActiveModel | None = None) -> SpeedLimit:
    """The limit the rig supervises for ``spec``: eq. (62) at the spec's stiffness for motions,
    the planned cruise speed plus the allowance for impact tests (their approach; after the
    contact the torque is cut and the rebound is the collision's)."""
    if isinstance(spec, ImpactSpec):
        # the longer of the nominal and the calibrated arm: the slower hub speed for the
        # planned tip speed (a calibration tightens the limit, never loosens it)
        radius = max((params or (model or NOMINAL).params).total_length_m,
                     NOMINAL_PARAMS.total_length_m if params is None else 0.0)
        return SpeedLimit(spec.impact_speed_m_s / radius * (1 + IMPACT_SPEED_ALLOWANCE), margin)
    return SpeedLimit(motion_limit_rad_s(spec, limits, hic_max, model), margin)
