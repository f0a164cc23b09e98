"""The events stream: persisted in the database, so that every API process sees the events of
every worker and a client can resume with Last-Event-ID.

Event ids grow in commit order: on SQLite writes are serialised anyway, on PostgreSQL
:meth:`EventBus.publish` locks the table, so that a reader that has seen id n never misses a
smaller id committed later.
"""

from __future__ import annotations

import asyncio
import json
import math
import re
import threading
import time
from collections.abc import AsyncIterator, Awaitable, Callable
from typing import Any

from sqlalchemy import func, select
from sqlalchemy.orm import Session, sessionmaker
from starlette.concurrency import run_in_threadpool

from vsl_lab.db.engine import lock_table
from vsl_lab.db.models import Event
from vsl_lab.errors import Invalid

MAX_EVENT_ID = 2**62
HEARTBEAT_S = 15.0
"""A comment line this often keeps idle connections (and proxies) open."""
AUTH_RECHECK_S = 0.5
"""How often an open stream checks that its token is still valid [s]."""
POLL_S = 0.05
_EVENT_ID = re.compile(r"[0-9]{1,19}")


class EventBus:
    """Publish events from any thread of any process; readers poll :meth:`since`.

    The newest id is read from the table at most every ``POLL_S`` per process, whatever the
    number of open streams, and a stream reads rows only when there are new ones.
    """

    def __init__(self, factory: sessionmaker[Session], progress_interval_s: float = 0.1) -> None:
        self.factory = factory
        self.progress_interval_s = progress_interval_s
        self._lock = threading.Lock()
        self._refresh_lock = threading.Lock()
        self._last_progress: dict[int, float] = {}
        self._latest_id = 0
        self._refreshed = -math.inf
        self.refresh()

    def refresh(self) -> int:
        """Read the newest event id from the database (any process may have written it)."""
        with self.factory() as session:
            newest = session.scalar(select(func.max(Event.id))) or 0
        with self._lock:
            self._latest_id = max(self._latest_id, int(newest))
            self._refreshed = time.monotonic()
            return self._latest_id

    @property
    def latest_id(self) -> int:
        """The newest event id, at most ``POLL_S`` old."""
        if time.monotonic() - self._refreshed >= POLL_S and self._refresh_lock.acquire(False):
            try:
                return self.refresh()
            finally:
                self._refresh_lock.release()
        return self._latest_id

    def fresh_latest_id(self) -> int | None:
        """The newest event id if it was read less than ``POLL_S`` ago (no database access,
        so a stream can skip its thread hop while nothing is new), else None."""
        if time.monotonic() - self._refreshed < POLL_S:
            return self._latest_id
        return None

    def publish(self, type_: str, data: dict[str, Any]) -> int:
        return self.publish_many([(type_, data)])[0]

    def publish_many(self, events: list[tuple[str, dict[str, Any]]]) -> list[int]:
        """Publish (type, data) events in one transaction, in order; returns their ids."""
        if not events:
            return []
        with self.factory.begin() as session:
            lock_table(session, Event.__tablename__)
            rows = [Event(type=type_, data=data) for type_, data in events]
            session.add_all(rows)
            session.flush()
            ids = [int(row.id) for row in rows]
        with self._lock:
            self._latest_id = max(self._latest_id, *ids)
        return ids

    def progress_event(self, item_id: int, data: dict[str, Any], final: bool = False
                       ) -> tuple[str, dict[str, Any]] | None:
        """The progress event :meth:`progress` would publish now (None: too soon after the
        last one), for :meth:`publish_many`."""
        now = time.monotonic()
        with self._lock:
            last = self._last_progress.get(item_id, 0.0)
            if not final and now - last < self.progress_interval_s:
                return None
            self._last_progress[item_id] = now
            if final:
                self._last_progress.pop(item_id, None)
        return "progress", {"item_id": item_id, **data}

    def progress(self, item_id: int, data: dict[str, Any], final: bool = False) -> None:
        """A progress event, at most one per ``progress_interval_s`` per item unless final."""
        event = self.progress_event(item_id, data, final)
        if event is not None:
            self.publish(*event)

    def since(self, last_id: int, limit: int = 500) -> list[Event]:
        if last_id >= self.latest_id:
            return []
        with self.factory() as session:
            return list(session.scalars(select(Event).where(Event.id > last_id)
                                        .order_by(Event.id).limit(limit)))


def parse_event_id(raw: str | None, name: str = "Last-Event-ID") -> int | None:
    """An event id from a header (decimal digits, ≤ 2**62); None if absent or empty."""
    if raw is None or not raw.strip():
        return None
    raw = raw.strip()
    if not _EVENT_ID.fullmatch(raw) or int(raw) > MAX_EVENT_ID:
        shown = raw[:20] + ("…" if len(raw) > 20 else "")
        raise Invalid(f"{name} must be an event id from this stream (decimal digits, at most "
                      f"{MAX_EVENT_ID}), got {shown!r}; omit it to start from now",
                      [{"path": name, "message": f"an integer from 0 to {MAX_EVENT_ID}"}])
    return int(raw)


async def stream(bus: EventBus, after_id: int, lifetime_s: float,
                 disconnected: Callable[[], Awaitable[bool]],
                 authorised: Callable[[], bool]) -> AsyncIterator[str]:
    """Server-Sent Events after ``after_id`` until the client leaves, the token is revoked
    (checked every ``AUTH_RECHECK_S``) or ``lifetime_s`` has passed (the client then resumes
    with ``Last-Event-ID``)."""
    loop = asyncio.get_running_loop()
    opened = idle_since = checked = loop.time()
    last = after_id
    yield "retry: 1000\n\n"
    while not await disconnected():
        now = loop.time()
        if now - opened >= lifetime_s:
            yield ": the stream's lifetime is over; reconnect with Last-Event-ID\n\n"
            return
        if now - checked >= AUTH_RECHECK_S:
            checked = now
            if not await run_in_threadpool(authorised):
                yield ('event: auth\ndata: {"message": "the token was revoked; '
                       'sign in with a valid token"}\n\n')
                return
        fresh = bus.fresh_latest_id()  # nothing new (and known so): no thread, no query
        batch = [] if fresh is not None and fresh <= last else await run_in_threadpool(
            bus.since, last)
        for ev in batch:
            last = ev.id
            yield f"id: {ev.id}\nevent: {ev.type}\ndata: {json.dumps(ev.data)}\n\n"
        if batch:
            idle_since = loop.time()
            continue
        if loop.time() - idle_since > HEARTBEAT_S:
            idle_since = loop.time()
            yield ": heartbeat\n\n"
        await asyncio.sleep(POLL_S)
