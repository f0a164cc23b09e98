"""Sweeps: expand one field's start → stop by step into specs for ``POST /queue/batch``."""

from __future__ import annotations

from fastapi import APIRouter

from vsl_lab.api.deps import ExpensiveViewer, LabDep
from vsl_lab.sweeps import SweepExpanded, SweepSpec, expand

router = APIRouter(tags=["queue"])


@router.post("/sweeps/expand", response_model=SweepExpanded)
def expand_sweep(sweep: SweepSpec, lab: LabDep, _: ExpensiveViewer) -> SweepExpanded:
    """The sweep's values (rounded to the step's precision) and its specs, each validated;
    nothing is queued: submit ``items`` with ``POST /queue/batch``."""
    return expand(sweep, lab.settings.max_batch)
