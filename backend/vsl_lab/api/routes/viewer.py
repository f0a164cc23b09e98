"""The 3D view: its address, tickets that let a browser into it, and its scene."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter
from pydantic import BaseModel, Field

from vsl_lab.api.deps import LabDep, Viewer
from vsl_lab.errors import Conflict

router = APIRouter(prefix="/viewer", tags=["viewer"])


class ViewerInfo(BaseModel):
    enabled: bool
    url: str | None


class ViewerTicket(BaseModel):
    ticket: str = Field(description="paste into the 3D view's 'ticket' field; single use")
    expires_in_s: float
    url: str


class SceneNode(BaseModel):
    name: str
    visible: bool
    position: list[float] = Field(description="[m]")


class ViewerClient(BaseModel):
    client_id: int
    authorised: bool
    replay_run_id: int | None
    nodes: list[SceneNode] = Field(description="its own scene; empty until authorised")


class SceneNodes(BaseModel):
    nodes: list[SceneNode] = Field(description="the shared scene every browser receives "
                                               "before it presents a ticket (no run data)")
    clients: list[ViewerClient]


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
    return ViewerTicket(ticket=t.secret, expires_in_s=t.expires_in_s, url=_url(lab))


@router.get("/scene", response_model=SceneNodes)
def scene(lab: LabDep, _: Viewer) -> SceneNodes:
    """The nodes the viewer created (shared and per browser), as the viewer recorded them."""
    if lab.viewer is None:
        return SceneNodes(nodes=[], clients=[])
    return SceneNodes.model_validate(lab.viewer.describe())
