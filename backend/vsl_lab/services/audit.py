"""The audit log: who submitted, cancelled, moved, stopped, or changed tokens."""

from __future__ import annotations

from typing import Any

from sqlalchemy.orm import Session

from vsl_lab.db.models import AuditEvent


def record(session: Session, actor: str, action: str, target: str | None = None,
           **detail: Any) -> None:
    """Add an audit row in the caller's transaction (so it commits with the change)."""
    session.add(AuditEvent(actor=actor, action=action, target=target, detail=detail))
