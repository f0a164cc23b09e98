"""Events: a Server-Sent Events stream of queue and run progress, resumable with Last-Event-ID."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Annotated, Any

from fastapi import APIRouter, Header, Query, Request
from fastapi.responses import StreamingResponse
from starlette.types import Receive, Scope, Send

from vsl_lab.api.deps import LabDep, Viewer
from vsl_lab.services import auth
from vsl_lab.services import events as service

router = APIRouter(tags=["events"])


class EventStream(StreamingResponse):
    """A stream that gives its slot back however it ends (even if it never started)."""

    def __init__(self, content: Any, release: Callable[[], None]) -> None:
        super().__init__(content, media_type="text/event-stream",
                         headers={"Cache-Control": "no-cache", "X-Accel-Buffering": "no"})
        self.release = release

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        try:
            await super().__call__(scope, receive, send)
        finally:
            self.release()


@router.get("/events", response_class=StreamingResponse,
            responses={200: {"content": {"text/event-stream": {}}}})
async def events(request: Request, lab: LabDep, who: Viewer,
                 last_event_id: Annotated[str | None, Header()] = None,
                 since: int | None = Query(None, ge=0, le=service.MAX_EVENT_ID,
                                           description="resume after this id"),
                 max_seconds: float | None = Query(None, gt=0, le=86400,
                                                   description="close the stream after this")
                 ) -> StreamingResponse:
    resume = since if since is not None else service.parse_event_id(last_event_id)
    start = lab.bus.refresh() if resume is None else resume
    lifetime = min(max_seconds or math.inf, lab.settings.event_stream_max_s)
    release = request.app.state.streams.acquire(who)  # 429 / 503 past a budget
    body = service.stream(lab.bus, start, lifetime, request.is_disconnected,
                          lambda: auth.is_active(lab.factory, who.token_id))
    return EventStream(body, release)
