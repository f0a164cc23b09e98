"""The replay timeline pushed to the dashboard: a change counter the viewer's threads bump, and
the Server-Sent Events stream of the 3D views' states that it wakes.

Whatever changes what a browser's 3D view shows (a replay frame, a seek, play/pause, speed, a
sign-in, a sign-out, a browser leaving) bumps :class:`Changes`; each open stream
(:func:`replay_stream`, ``GET /api/v1/viewer/replay/events``) wakes at once and sends the
states of the browsers its caller may see, so the plots' cursor moves on the same frame as the
3D view, without polling. Pure asyncio: no web framework here.
"""

from __future__ import annotations

import asyncio
import json
import threading
import time
from collections.abc import AsyncIterator, Awaitable, Callable
from typing import Any

__all__ = ["Changes", "replay_stream"]

HEARTBEAT_S = 10.0
"""A comment line this often keeps an idle stream open through proxies [s]."""
RECHECK_S = 1.0
"""How often a stream re-checks its token [s]."""


class Changes:
    """A counter of changes; coroutines wait for it to pass a value they have seen.
    ``bump`` is called from any thread (the viewer's frame loop, viser's handlers, requests)."""

    def __init__(self) -> None:
        self.version = 0
        self._lock = threading.Lock()
        self._waiters: set[tuple[asyncio.AbstractEventLoop, asyncio.Event]] = set()

    def bump(self) -> None:
        with self._lock:
            self.version += 1
            waiters = list(self._waiters)
        for loop, event in waiters:
            try:
                loop.call_soon_threadsafe(event.set)
            except RuntimeError:  # its loop has closed: the stream is gone
                pass

    async def wait(self, seen: int, timeout_s: float) -> int:
        """The version once it differs from ``seen``, or after ``timeout_s``."""
        event = asyncio.Event()
        entry = (asyncio.get_running_loop(), event)
        with self._lock:
            if self.version != seen:
                return self.version
            self._waiters.add(entry)
        try:
            await asyncio.wait_for(event.wait(), timeout_s)
        except TimeoutError:
            pass
        finally:
            with self._lock:
                self._waiters.discard(entry)
        return self.version


async def replay_stream(changes: Changes, states: Callable[[], list[dict[str, Any]]],
                        lifetime_s: float, is_disconnected: Callable[[], Awaitable[bool]],
                        token_valid: Callable[[], bool]) -> AsyncIterator[str]:
    """``event: replay`` with ``{"clients": states()}`` now and at every change (only when the
    states differ from the last sent); ``event: auth`` and the end when the token is revoked;
    the end after ``lifetime_s``."""
    start = time.monotonic()
    next_check = start + RECHECK_S
    last_sent = ""
    last_beat = start
    seen = -1
    while time.monotonic() - start < lifetime_s:
        now = time.monotonic()
        if now >= next_check:
            next_check = now + RECHECK_S
            if await is_disconnected():
                return
            if not await asyncio.to_thread(token_valid):
                yield "event: auth\ndata: {\"message\": \"your token was revoked\"}\n\n"
                return
        if seen != changes.version:
            seen = changes.version
            body = json.dumps({"clients": states(), "sent_at_s": time.time()})
            if body.split('"sent_at_s"')[0] != last_sent.split('"sent_at_s"')[0]:
                last_sent = body
                last_beat = now
                yield f"event: replay\ndata: {body}\n\n"
        if now - last_beat >= HEARTBEAT_S:
            last_beat = now
            yield ": still here\n\n"
        await changes.wait(seen, min(RECHECK_S, max(0.01, next_check - time.monotonic())))
    yield ": the stream's lifetime is over; open it again\n\n"
