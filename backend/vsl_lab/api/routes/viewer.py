"""The 3D view's address, and the names of the nodes in its scene."""

from __future__ import annotations

from fastapi import APIRouter
from pydantic import BaseModel

from vsl_lab.api.deps import LabDep, Viewer

router = APIRouter(prefix="/viewer", tags=["viewer"])


class ViewerInfo(BaseModel):
    enabled: bool
    url: str | None


class SceneNodes(BaseModel):
    nodes: list[str]


@router.get("", response_model=ViewerInfo)
def info(lab: LabDep, _: Viewer) -> ViewerInfo:
    if lab.viewer is None:
        return ViewerInfo(enabled=False, url=None)
    host = lab.settings.viewer_host if lab.settings.viewer_host != "0.0.0.0" else "127.0.0.1"
    return ViewerInfo(enabled=True, url=f"http://{host}:{lab.viewer.server.get_port()}")


@router.get("/scene", response_model=SceneNodes)
def scene(lab: LabDep, _: Viewer) -> SceneNodes:
    """The viser server's own scene graph (what a connecting browser receives)."""
    if lab.viewer is None:
        return SceneNodes(nodes=[])
    return SceneNodes(nodes=sorted(lab.viewer.server.scene._handle_from_node_name))
