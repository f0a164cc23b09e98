"""A sweep design's dry run: its cells, each one's planned duration and the interlock's verdict,
with the total, and nothing queued (``POST /sweeps/preview``; ``POST /queue/batch`` queues)."""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import Executor

from pydantic import BaseModel, Field

from vsl_lab.rig.base import RigLimits
from vsl_lab.services.validation import (
    ActiveModel,
    RunBounds,
    batch_errors,
    check_submission_size,
    planned_duration_s,
)
from vsl_lab.specs import SPEC_CLASSES
from vsl_lab.sweep_design import DesignExpanded, SweepDesign, expand

POOL_MIN_SPECS = 16
"""As ``POST /queue/batch``: fewer cells are predicted quicker in the request's thread."""


class CellVerdict(BaseModel):
    index: int = Field(description="the cell's place in items (0-based)")
    values: dict[str, float] = Field(description="the factors' values in this cell")
    duration_s: float = Field(description="planned duration on the rig [s]")
    accepted: bool = Field(description="the interlock (and every other check) would queue it")
    errors: list[dict[str, str]] = Field(description="why not: path items.<i>.<field>, message")


class SweepPreview(DesignExpanded):
    total_duration_s: float = Field(description="sum of the cells' planned durations [s]")
    refused: int = Field(description="cells that would be refused: the batch would be refused")
    cells: list[CellVerdict]


def preview(design: SweepDesign, max_points: int, limits: RigLimits, hic_max: float,
            bounds: RunBounds, model: ActiveModel | None,
            executor: Callable[[], Executor | None] = lambda: None) -> SweepPreview:
    """The design expanded, with each cell's planned duration and verdict; nothing queued.
    ``executor()``: the lab's pool for the interlock's predictions, asked for only when
    there are at least :data:`POOL_MIN_SPECS` cells."""
    x = expand(design, max_points)
    specs = [SPEC_CLASSES[it["kind"]].model_validate(it) for it in x.items]
    check_submission_size(specs, bounds)
    pool = executor() if len(specs) >= POOL_MIN_SPECS else None
    errors = batch_errors(specs, limits, hic_max, bounds, model=model, executor=pool)
    durations = [planned_duration_s(s) for s in specs]
    cells = [CellVerdict(index=i, values=dict(zip(x.fields, p, strict=True)), duration_s=d,
                         accepted=not e, errors=e)
             for i, (p, d, e) in enumerate(zip(x.points, durations, errors, strict=True))]
    return SweepPreview(**x.model_dump(), total_duration_s=sum(durations),
                        refused=sum(1 for c in cells if not c.accepted), cells=cells)
