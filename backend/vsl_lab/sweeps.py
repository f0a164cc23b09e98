"""Parameter sweeps: one spec field from ``start`` to ``stop`` by ``step``, expanded to specs.

Each value is rounded to the precision the user wrote (the most decimals of ``start`` and
``step``), so that 0.1 → 0.5 by 0.1 gives 0.3, not 0.30000000000000004, and a filter
``impact_speed_m_s = 0.3`` finds the run. A step of zero, a step that goes away from ``stop``,
a single point, too many points, a value out of the field's range and a field that is not a
number of the experiment are refused with a 422 naming the field to change.
"""

from __future__ import annotations

import math
from decimal import Decimal
from typing import Any

from pydantic import BaseModel, Field, TypeAdapter, ValidationError

from vsl_lab.errors import Invalid
from vsl_lab.specs import ExperimentSpec, ImpactSpec, MotionSpec, _Spec, spec_class

MAX_DECIMALS = 12
SPEC_ADAPTER: TypeAdapter[MotionSpec | ImpactSpec] = TypeAdapter(ExperimentSpec)


class SweepSpec(_Spec):
    """A sweep of one field of ``base`` over start, start + step, …, up to stop."""

    base: ExperimentSpec = Field(description="the experiment; every other field keeps its value")
    field: str = Field(min_length=1, max_length=64,
                       description="a numeric field of the experiment, e.g. impact_speed_m_s")
    start: float = Field(description="the first value, in the field's unit")
    stop: float = Field(description="the last value (included when a step lands on it)")
    step: float = Field(description="≠ 0, towards stop (negative to sweep downwards)")


class SweepExpanded(BaseModel):
    field: str
    values: list[float] = Field(description="the swept values, rounded to the step's precision")
    items: list[dict[str, Any]] = Field(description="the specs, ready for POST /queue/batch")
    count: int


def numeric_fields(kind: str) -> tuple[str, ...]:
    """The top-level number fields of an experiment kind's spec (what a sweep may vary)."""
    model = spec_class(kind)
    return tuple(name for name, f in model.model_fields.items()
                 if f.annotation in (float, int) and name not in model.unused_fields)


def decimals(x: float) -> int:
    """The decimals ``x`` was written with (at most MAX_DECIMALS)."""
    exponent = Decimal(repr(x)).normalize().as_tuple().exponent
    return min(MAX_DECIMALS, max(0, -exponent)) if isinstance(exponent, int) else 0


def _invalid(path: str, message: str) -> Invalid:
    return Invalid(message, [{"path": path, "message": message}])


def _points(sweep: SweepSpec, max_points: int) -> list[float]:
    return range_points(sweep.start, sweep.stop, sweep.step, max_points)


def range_points(start: float, stop: float, step: float, max_points: int) -> list[float]:
    """start, start + step, … up to stop, rounded to the precision of start and step; a bad
    range is refused naming ``step`` or ``stop``."""
    if step == 0:
        raise _invalid("step", "step must not be 0 (e.g. 0.1)")
    if stop == start:
        raise _invalid("stop", f"stop equals start ({start:g}): a sweep needs two or more "
                               "values; submit a single experiment instead")
    if (stop - start) * step < 0:
        raise _invalid("step", f"a step of {step:g} goes away from stop ({start:g} → "
                               f"{stop:g}); use {-step:g}")
    spans = (stop - start) / step
    if not math.isfinite(spans) or spans + 1 > max_points:
        raise _invalid("step", f"{start:g} → {stop:g} by {step:g} makes more than "
                               f"{max_points} values (the batch limit); use a larger step")
    n = math.floor(spans + 1e-9) + 1
    if n < 2:
        raise _invalid("step", f"a step of {step:g} passes stop ({stop:g}) at once: "
                               "use a smaller step")
    digits = max(decimals(start), decimals(step))
    return [round(start + i * step, digits) for i in range(n)]


def expand(sweep: SweepSpec, max_points: int) -> SweepExpanded:
    """The sweep's specs, each one validated as a single submission would be."""
    fields = numeric_fields(sweep.base.kind)
    if sweep.field not in fields:
        raise _invalid("field", f"{sweep.field!r} is not a number of the {sweep.base.kind} "
                                f"experiment; sweep one of: {', '.join(fields)}")
    integer = type(getattr(sweep.base, sweep.field)) is int
    if integer and not (sweep.start.is_integer() and sweep.step.is_integer()):
        raise _invalid("step", f"{sweep.field} takes whole numbers: give an integer start "
                               "and step")
    values = _points(sweep, max_points)
    base = sweep.base.model_dump()
    items = []
    for i, value in enumerate(values):
        if sweep.field == "target_angle_rad" and value == 0:
            raise _invalid("start", f"value {i + 1} of the sweep is a 0 rad move, which does "
                                    "not move the arm: choose start and step to skip 0")
        try:
            spec = SPEC_ADAPTER.validate_python({**base, sweep.field: int(value) if integer
                                          else value})
        except ValidationError as exc:
            path = "start" if i == 0 else "stop"
            reason = exc.errors()[0]["msg"]
            raise _invalid(path, f"{sweep.field} = {value:g} (value {i + 1} of the sweep): "
                                 f"{reason}") from exc
        items.append(spec.model_dump())
    return SweepExpanded(field=sweep.field, values=values, items=items, count=len(items))
