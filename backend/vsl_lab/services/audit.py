"""The audit log: who submitted, cancelled, moved, stopped, or changed tokens."""

from __future__ import annotations

from typing import Any

from sqlalchemy.orm import Session

from vsl_lab.db.models import AuditEvent

TARGET_CHARS = 64


def record(session: Session, actor: str, action: str, target: str | None = None,
           **detail: Any) -> None:
    """Add an audit row in the caller's transaction (so it commits with the change).

    ``target`` is clipped to its column's 64 characters (PostgreSQL enforces the length,
    SQLite does not); callers with longer targets put the whole in ``detail``.
    """
    if target is not None and len(target) > TARGET_CHARS:
        detail.setdefault("target", target)
        target = target[:TARGET_CHARS - 1] + "…"
    session.add(AuditEvent(actor=actor[:64], action=action, target=target, detail=detail))
