"""Sweeps: expand one field's start → stop by step, or a design of several factors (grid,
list, random, Latin hypercube), into specs for ``POST /queue/batch``; a design's dry run."""

from __future__ import annotations

from fastapi import APIRouter

from vsl_lab.api.deps import ExpensiveViewer, LabDep
from vsl_lab.services.sweep_preview import SweepPreview, preview
from vsl_lab.sweep_design import SweepDesign
from vsl_lab.sweeps import SweepExpanded, SweepSpec, expand

router = APIRouter(tags=["queue"])


@router.post("/sweeps/expand", response_model=SweepExpanded)
def expand_sweep(sweep: SweepSpec, lab: LabDep, _: ExpensiveViewer) -> SweepExpanded:
    """The sweep's values (rounded to the step's precision) and its specs, each validated;
    nothing is queued: submit ``items`` with ``POST /queue/batch``."""
    return expand(sweep, lab.settings.max_batch)


@router.post("/sweeps/preview", response_model=SweepPreview)
def preview_design(design: SweepDesign, lab: LabDep, _: ExpensiveViewer) -> SweepPreview:
    """A dry run of a design of several factors: its cells (``items``, ready for ``POST
    /queue/batch``), the count, each cell's planned duration and the total, and the interlock's
    verdict on each cell, as a submission would get it. Nothing is queued."""
    return preview(design, lab.settings.max_batch, lab.rig.limits, lab.settings.hic_max,
                   lab.run_bounds, lab.models(), executor=lab.interlock_executor)
