"""Response models of the API: one family per entity (Public, list with count)."""

from __future__ import annotations

from datetime import datetime
from typing import Any

from pydantic import BaseModel, ConfigDict, Field


class _Public(BaseModel):
    model_config = ConfigDict(from_attributes=True)


class QueueItemPublic(_Public):
    id: int
    position: int | None
    state: str
    kind: str
    spec: dict[str, Any]
    batch_id: str | None
    submitted_by: str
    created_at: datetime
    started_at: datetime | None
    finished_at: datetime | None
    progress: float
    error: str | None
    run_id: int | None


class QueueItemList(BaseModel):
    items: list[QueueItemPublic]
    count: int


class QueueState(BaseModel):
    paused: bool
    running_item_id: int | None
    queued: int


class MovePosition(BaseModel):
    model_config = ConfigDict(extra="forbid")
    position: int = Field(ge=1, description="New place in the queue, 1 = next")


class RunPublic(_Public):
    id: int
    status: str
    kind: str
    spec: dict[str, Any]
    rig_mode: str
    software_version: str
    created_at: datetime
    started_at: datetime | None
    finished_at: datetime | None
    error: str | None
    channels: list[str]
    sample_rate_hz: float
    n_samples: int
    gaps: list[Any]
    tags: list[str]
    note: str | None
    controller: str | None
    stiffness_mode: str | None
    link_mode: str | None
    covering: str | None
    target_angle_rad: float | None
    v_max_rad_s: float | None
    a_max_rad_s2: float | None
    j_max_rad_s3: float | None
    impact_speed_m_s: float | None
    seed: int | None
    duration_s: float | None
    hic15: float | None
    hic15_first_phase: float | None
    peak_force_n: float | None
    peak_head_accel_g: float | None
    tip_deflection_rms_mm: float | None
    tracking_error_rms_rad: float | None
    tracking_error_max_rad: float | None
    peak_speed_rad_s: float | None
    peak_torque_nm: float | None
    metrics_extra: dict[str, Any]


class RunList(BaseModel):
    items: list[RunPublic]
    count: int = Field(description="Runs matching the filter, over all pages")
    next_cursor: str | None


class RunAnnotation(BaseModel):
    model_config = ConfigDict(extra="forbid")
    tags: list[str] | None = None
    note: str | None = None


class SeriesJson(BaseModel):
    run_id: int
    sample_rate_hz: float
    decimate: int
    t_s: list[float]
    channels: dict[str, list[float]]


class RigStatusPublic(BaseModel):
    mode: str
    connected: bool
    busy: bool
    estopped: bool
    k_link_n_per_m: float | None
    pressure_pa: float | None
    detail: str
    velocity_limit_rad_s: float = Field(description="HIC-derived VC limit (eq. 62)")
    hic_max: float
    queue_held: str | None = Field(None, description="why the queue holds (after an e-stop)")
    notes: list[str] = Field([], description="what the rig said; what could not be stored")


class TokenCreate(BaseModel):
    model_config = ConfigDict(extra="forbid")
    name: str = Field(min_length=1, max_length=64)
    role: str = Field(pattern="^(viewer|operator|admin)$")


class TokenPublic(_Public):
    id: int
    name: str
    role: str
    prefix: str
    created_at: datetime
    revoked_at: datetime | None


class TokenCreated(TokenPublic):
    token: str = Field(description="The secret; shown this once only")


class TokenList(BaseModel):
    items: list[TokenPublic]
    count: int


class Me(BaseModel):
    name: str
    role: str


class Message(BaseModel):
    message: str


class Health(BaseModel):
    status: str
    version: str


class FieldError(BaseModel):
    path: str = Field(description="Dotted path of the invalid field, e.g. items.0.v_max_rad_s")
    message: str


class ErrorBody(BaseModel):
    """Every error answer: a message a person can act on, and per-field details."""

    message: str
    errors: list[FieldError] = []
