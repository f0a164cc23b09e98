"""The audit log (admin): who submitted, cancelled, moved, aborted, e-stopped, made tokens."""

from __future__ import annotations

from datetime import datetime
from typing import Any

from fastapi import APIRouter, Query
from pydantic import BaseModel, ConfigDict
from sqlalchemy import select

from vsl_lab.api.deps import Admin, SessionDep
from vsl_lab.db.models import AuditEvent

router = APIRouter(tags=["auth"])


class AuditPublic(BaseModel):
    model_config = ConfigDict(from_attributes=True)
    id: int
    at: datetime
    actor: str
    action: str
    target: str | None
    detail: dict[str, Any]


class AuditList(BaseModel):
    items: list[AuditPublic]
    count: int


@router.get("/audit", response_model=AuditList)
def audit_log(session: SessionDep, _: Admin, limit: int = Query(100, ge=1, le=1000),
              before_id: int | None = Query(None, ge=1, le=2**62),
              action: str | None = Query(None, max_length=32)) -> AuditList:
    q = select(AuditEvent)
    if before_id is not None:
        q = q.where(AuditEvent.id < before_id)
    if action:
        q = q.where(AuditEvent.action == action)
    rows = [AuditPublic.model_validate(r) for r in
            session.scalars(q.order_by(AuditEvent.id.desc()).limit(limit))]
    return AuditList(items=rows, count=len(rows))
