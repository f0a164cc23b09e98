"""Events: a Server-Sent Events stream of queue and run progress, resumable with Last-Event-ID."""

from __future__ import annotations

import asyncio
import json
from collections.abc import AsyncIterator
from typing import Annotated

from fastapi import APIRouter, Header, Query, Request
from fastapi.responses import StreamingResponse
from starlette.concurrency import run_in_threadpool

from vsl_lab.api.deps import LabDep, Viewer

router = APIRouter(tags=["events"])
HEARTBEAT_S = 15.0


@router.get("/events", response_class=StreamingResponse,
            responses={200: {"content": {"text/event-stream": {}}}})
async def events(request: Request, lab: LabDep, _: Viewer,
                 last_event_id: Annotated[str | None, Header()] = None,
                 since: int | None = Query(None, ge=0, description="resume after this id"),
                 max_seconds: float | None = Query(None, gt=0, le=86400,
                                                   description="close the stream after this")
                 ) -> StreamingResponse:
    start = since if since is not None else (int(last_event_id) if last_event_id and
                                             last_event_id.isdigit() else lab.bus.latest_id)

    async def stream() -> AsyncIterator[str]:
        last = start
        loop = asyncio.get_running_loop()
        opened = idle_since = loop.time()
        yield "retry: 1000\n\n"
        while not await request.is_disconnected():
            if max_seconds is not None and loop.time() - opened > max_seconds:
                return
            batch = await run_in_threadpool(lab.bus.since, last)
            for ev in batch:
                last = ev.id
                yield f"id: {ev.id}\nevent: {ev.type}\ndata: {json.dumps(ev.data)}\n\n"
            if batch:
                idle_since = loop.time()
                continue
            if loop.time() - idle_since > HEARTBEAT_S:
                idle_since = loop.time()
                yield ": heartbeat\n\n"
            await asyncio.sleep(0.05)

    return StreamingResponse(stream(), media_type="text/event-stream",
                             headers={"Cache-Control": "no-cache", "X-Accel-Buffering": "no"})
