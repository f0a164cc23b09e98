"""The events stream: persisted in SQLite so that a client can resume with Last-Event-ID."""

from __future__ import annotations

import threading
import time
from typing import Any

from sqlalchemy import func, select
from sqlalchemy.orm import Session, sessionmaker

from vsl_lab.db.models import Event


class EventBus:
    """Publish events from any thread; readers poll :meth:`since` (cheap: an indexed range)."""

    def __init__(self, factory: sessionmaker[Session], progress_interval_s: float = 0.1) -> None:
        self.factory = factory
        self.progress_interval_s = progress_interval_s
        self._lock = threading.Lock()
        self._last_progress: dict[int, float] = {}
        with factory() as session:
            self.latest_id = session.scalar(select(func.max(Event.id))) or 0

    def publish(self, type_: str, data: dict[str, Any]) -> int:
        with self.factory.begin() as session:
            event = Event(type=type_, data=data)
            session.add(event)
            session.flush()
            event_id = event.id
        with self._lock:
            self.latest_id = max(self.latest_id, event_id)
        return event_id

    def progress(self, item_id: int, data: dict[str, Any], final: bool = False) -> None:
        """A progress event, at most one per ``progress_interval_s`` per item unless final."""
        now = time.monotonic()
        with self._lock:
            last = self._last_progress.get(item_id, 0.0)
            if not final and now - last < self.progress_interval_s:
                return
            self._last_progress[item_id] = now
            if final:
                self._last_progress.pop(item_id, None)
        self.publish("progress", {"item_id": item_id, **data})

    def since(self, last_id: int, limit: int = 500) -> list[Event]:
        if last_id >= self.latest_id:
            return []
        with self.factory() as session:
            return list(session.scalars(select(Event).where(Event.id > last_id)
                                        .order_by(Event.id).limit(limit)))
