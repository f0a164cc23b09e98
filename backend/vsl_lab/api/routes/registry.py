"""The registry: every run metric and spec parameter, with labels, units and kinds."""

from __future__ import annotations

from fastapi import APIRouter

from vsl_lab import registry
from vsl_lab.api.deps import Viewer
from vsl_lab.schemas import RegistryPublic

router = APIRouter(tags=["registry"])


@router.get("/registry", response_model=RegistryPublic)
def get_registry(_: Viewer) -> RegistryPublic:
    """The metrics and parameters the runs table, compare and filters can name."""
    return RegistryPublic.model_validate(registry.as_json())
