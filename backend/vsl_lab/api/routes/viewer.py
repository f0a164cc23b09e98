"""The 3D view: its address, tickets that let a browser into it, its scene, and the replay
timeline (set, read, and pushed as it changes)."""

from __future__ import annotations

import math
from typing import Any
from urllib.parse import quote

from fastapi import APIRouter, Query, Request
from fastapi.responses import StreamingResponse
from pydantic import BaseModel, ConfigDict, Field

from vsl_lab.api.deps import LabDep, Viewer
from vsl_lab.api.routes.events import EventStream
from vsl_lab.errors import Conflict
from vsl_lab.services import auth
from vsl_lab.services.tickets import ticket_tag
from vsl_lab.viewer import PENDING_S, SPEED_MAX, SPEED_MIN, URL_TICKET, replay_stream

router = APIRouter(prefix="/viewer", tags=["viewer"])


class ViewerInfo(BaseModel):
    enabled: bool
    url: str | None


class ViewerTicket(BaseModel):
    ticket: str = Field(description="paste into the 3D view's 'ticket' field, or open "
                                    "view_url; single use")
    expires_in_s: float
    url: str
    view_url: str = Field(description="the 3D view's address with this ticket in its "
                                      "websocket's address: opening it signs that browser in "
                                      "(once, within expires_in_s)")
    tag: str = Field(description="the ticket's public name; GET /viewer/replay reports it "
                                 "as ticket_tag of the browser it signed in")


class SceneNode(BaseModel):
    name: str
    visible: bool
    position: list[float] = Field(description="[m]")
    text: str | None = Field(None, description="a label's text")
    points: list[list[float]] | None = Field(
        None, description="the force arrow: [tail, head] [m]; its length stands for force_n")
    force_n: float | None = Field(None, description="the force the arrow stands for [N]")


class LiveFrames(BaseModel):
    run_id: int
    frames: int = Field(description="live frames drawn in this browser's scene")
    frames_with_head: int
    frames_with_contact: int = Field(description="frames that showed the contact and force")
    peak_force_n: float = Field(description="the largest force an arrow showed [N]")


class ViewerClient(BaseModel):
    client_id: int
    authorised: bool
    replay_run_id: int | None
    camera: dict[str, list[float]] | None = Field(
        None, description="where the view aimed this browser's camera: position, look_at [m]")
    live: LiveFrames | None = Field(None, description="the latest live run it was shown")
    nodes: list[SceneNode] = Field(description="its own scene; empty until authorised")


class SceneNodes(BaseModel):
    live: LiveFrames | None = Field(None, description="the latest live run it was shown")
    nodes: list[SceneNode] = Field(description="the shared scene every browser receives "
                                               "before it presents a ticket (no run data)")
    clients: list[ViewerClient] = Field(description="the 3D-view browsers signed in with your "
                                                    "token (an admin: every one)")


def _url(lab: Any) -> str:
    host = lab.settings.viewer_host if lab.settings.viewer_host != "0.0.0.0" else "127.0.0.1"
    return f"http://{host}:{lab.viewer.server.get_port()}"


@router.get("", response_model=ViewerInfo)
def info(lab: LabDep, _: Viewer) -> ViewerInfo:
    if lab.viewer is None:
        return ViewerInfo(enabled=False, url=None)
    return ViewerInfo(enabled=True, url=_url(lab))


@router.post("/ticket", response_model=ViewerTicket)
def ticket(lab: LabDep, who: Viewer) -> ViewerTicket:
    """A single-use ticket, valid for ``viewer_ticket_ttl_s``, that lets one browser's
    connection to the 3D view see runs and the live state (with the caller's authority)."""
    if lab.viewer is None:
        raise Conflict("the 3D viewer is disabled on this server")
    t = lab.viewer.tickets.issue(who)
    url = _url(lab)
    ws = url.replace("http://", "ws://", 1).replace("https://", "wss://", 1)
    view_url = f"{url}/?websocket={quote(f'{ws}/?{URL_TICKET}={t.secret}', safe='')}"
    return ViewerTicket(ticket=t.secret, expires_in_s=t.expires_in_s, url=url,
                        view_url=view_url, tag=ticket_tag(t.secret))


@router.get("/scene", response_model=SceneNodes)
def scene(lab: LabDep, who: Viewer) -> SceneNodes:
    """The nodes the viewer created: the shared scene, and those of each browser signed in
    with your token (an admin: every one), as the viewer recorded them."""
    if lab.viewer is None:
        return SceneNodes(nodes=[], clients=[])
    return SceneNodes.model_validate(lab.viewer.describe(who))


class ReplayCommand(BaseModel):
    """What a browser's 3D view shows: a run at a time, playing or paused, at a speed."""

    model_config = ConfigDict(extra="forbid")
    run_id: int = Field(ge=1, le=2**62, description="the stored run to show")
    t_s: float | None = Field(allow_inf_nan=False, ge=-1e6, le=1e6,
                              description="time on the run's clock [s], as its series and "
                                          "plots count it (an impact's record starts before "
                                          "the contact, t < 0); the nearest sample is shown, "
                                          "clamped to the record. null: where the view is "
                                          "(play, pause or a new speed without a seek)")
    speed: float = Field(1.0, ge=SPEED_MIN, le=SPEED_MAX,
                         description="replay time per wall-clock time [-]: 0.001 (slow "
                                     "motion: a 4 ms contact lasts 4 s) to 2")
    playing: bool = False
    step: int = Field(0, ge=-10_000, le=10_000,
                      description="then move by this many samples (−1: the previous one) and "
                                  "pause; with t_s null, from where the view is")
    client_id: int | None = Field(None, ge=0, le=2**62,
                                  description="one browser (from GET); null: every browser "
                                              "signed in with your token, and those it signs "
                                              f"in within {PENDING_S:g} s")


class ReplayState(BaseModel):
    client_id: int
    run_id: int | None
    t_s: float = Field(description="the shown time [s] = sample_index / sample_rate_hz")
    speed: float
    playing: bool
    duration_s: float | None = Field(description="the record's length [s] (None: no run)")
    sample_index: int | None = None
    sample_rate_hz: float | None = None
    ticket_tag: str | None = Field(None, description="the tag of the ticket that signed this "
                                                     "browser in (POST /viewer/ticket)")
    contact_force_n: float | None = Field(None, description="the contact force at the shown "
                                                            "sample [N] (an impact)")


class ReplayStates(BaseModel):
    clients: list[ReplayState] = Field(description="the 3D-view browsers signed in with your "
                                                   "token (an admin: every one)")


def _viewer(lab: Any) -> Any:
    if lab.viewer is None:
        raise Conflict("the 3D viewer is disabled on this server (VSL_LAB_VIEWER_ENABLED)")
    return lab.viewer


@router.get("/replay", response_model=ReplayStates)
def replay_state(lab: LabDep, who: Viewer) -> ReplayStates:
    """What each 3D-view browser signed in with your token shows (an admin: every one): its
    run, time, speed, play/pause. The 3D view's own controls change it, so plots can follow."""
    return ReplayStates.model_validate({"clients": _viewer(lab).replay_states(who)})


@router.post("/replay", response_model=ReplayStates)
def replay(lab: LabDep, who: Viewer, body: ReplayCommand) -> ReplayStates:
    """Show a run at ``t_s`` in one browser (``client_id``) or in every browser signed in with
    your token; it changes what a 3D view shows, nothing on the rig."""
    states = _viewer(lab).set_replay(body.run_id, body.t_s, body.speed, body.playing,
                                     body.client_id, who, body.step)
    return ReplayStates.model_validate({"clients": states})


@router.get("/replay/events", response_class=StreamingResponse,
            responses={200: {"content": {"text/event-stream": {}}}})
async def replay_events(request: Request, lab: LabDep, who: Viewer,
                        max_seconds: float | None = Query(None, gt=0, le=86400,
                                                          description="close the stream "
                                                                      "after this")
                        ) -> StreamingResponse:
    """Server-Sent Events: ``event: replay`` with what ``GET /viewer/replay`` answers, at once
    and whenever it changes (each replay frame, seek, play/pause, sign-in, sign-out), so the
    dashboard's plots follow the 3D view without polling. Counted like ``/events`` streams."""
    viewer = _viewer(lab)
    lifetime = min(max_seconds or math.inf, lab.settings.event_stream_max_s)
    release = request.app.state.streams.acquire(who)  # 429 / 503 past a budget
    body = replay_stream(viewer.changes, lambda: viewer.replay_states(who), lifetime,
                         request.is_disconnected, lambda: auth.is_active(lab.factory,
                                                                         who.token_id))
    return EventStream(body, release)
