"""Planning preview: the duration and profile of a move before it is submitted."""

from __future__ import annotations

from fastapi import APIRouter
from pydantic import BaseModel, ConfigDict, Field

from vsl.planning import plan_rest_to_rest
from vsl_lab.api.deps import LabDep, Viewer
from vsl_lab.services.validation import velocity_limit_rad_s

router = APIRouter(tags=["plan"])


class PlanRequest(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    target_angle_rad: float = Field(ge=-50, le=50)
    v_max_rad_s: float = Field(gt=0, le=100)
    a_max_rad_s2: float = Field(gt=0, le=1000)
    j_max_rad_s3: float = Field(gt=0, le=10000)


class PlanPreview(BaseModel):
    duration_s: float
    profile: int = Field(description="1 none, 2 only AC, 3 only VC, 4 both reached (§3.4.2)")
    peak_velocity_rad_s: float
    velocity_limit_rad_s: float = Field(description="HIC-derived VC limit (eq. 62)")
    within_limit: bool


@router.post("/plan", response_model=PlanPreview)
def plan(body: PlanRequest, lab: LabDep, _: Viewer) -> PlanPreview:
    tr = plan_rest_to_rest(body.target_angle_rad, body.v_max_rad_s, body.a_max_rad_s2,
                           body.j_max_rad_s3)
    limit = velocity_limit_rad_s(lab.settings.hic_max, lab.rig.limits, lab.models())
    return PlanPreview(duration_s=tr.duration_s, profile=int(tr.profile),
                       peak_velocity_rad_s=tr.peak_velocity_rad_s, velocity_limit_rad_s=limit,
                       within_limit=body.v_max_rad_s <= limit)
