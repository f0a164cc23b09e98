"""Designs of several factors: a grid of ranges and lists, or random / Latin hypercube samples
within bounds, expanded to one validated spec per cell.

A factor names one number of the experiment (as a one-field sweep does, ``sweeps.py``) and
gives its values as a range ``start → stop by step``, a list, or bounds ``low, high``. A
``grid`` crosses every factor's values (the first factor varies slowest); ``random`` draws
``samples`` points uniformly within the bounds and ``lhs`` a Latin hypercube of ``samples``
points (``scipy.stats.qmc.LatinHypercube``, one point in each of ``samples`` strata of every
factor), both seeded. Drawn values are rounded to the bounds' precision plus three digits
(whole numbers for an integer field). Every cell is validated as a single submission would
be; a refused value names the factor and the cell.
"""

from __future__ import annotations

import itertools
import math
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, Field, ValidationError

from vsl_lab.errors import Invalid
from vsl_lab.specs import ExperimentSpec, _Spec
from vsl_lab.sweeps import SPEC_ADAPTER, decimals, numeric_fields, range_points

MAX_FACTORS = 6
DRAW_DIGITS = 3
"""Digits a drawn value keeps beyond the precision of its bounds."""


class Factor(_Spec):
    """One number of the experiment and its values: a range, a list, or bounds."""

    field: str = Field(min_length=1, max_length=64,
                       description="a numeric field of the experiment, e.g. impact_speed_m_s")
    start: float | None = Field(None, description="range: the first value")
    stop: float | None = Field(None, description="range: the last value")
    step: float | None = Field(None, description="range: ≠ 0, towards stop")
    values: list[float] | None = Field(None, min_length=1, max_length=1000,
                                       description="list: exactly these values")
    low: float | None = Field(None, description="random / lhs: the smallest value")
    high: float | None = Field(None, description="random / lhs: the largest value")


class SweepDesign(_Spec):
    """Several factors of ``base``, crossed on a grid or sampled within bounds."""

    base: ExperimentSpec = Field(description="the experiment; every other field keeps its value")
    factors: list[Factor] = Field(min_length=1, max_length=MAX_FACTORS)
    method: Literal["grid", "random", "lhs"] = Field(
        "grid", description="grid: every combination of the factors' ranges and lists; "
                            "random / lhs: `samples` points within the factors' bounds")
    samples: int | None = Field(None, ge=1, le=100_000, description="random / lhs: points")
    seed: int = Field(0, ge=0, le=2**31 - 1, description="random / lhs: the generator's seed")


class DesignExpanded(BaseModel):
    fields: list[str] = Field(description="the factors' fields, in order")
    points: list[list[float]] = Field(description="each cell's values, in the fields' order")
    items: list[dict[str, Any]] = Field(description="the specs, ready for POST /queue/batch")
    count: int


def _bad(path: str, message: str) -> Invalid:
    return Invalid(message, [{"path": path, "message": message}])


def _grid_values(f: Factor, i: int, max_points: int) -> list[float]:
    path = f"factors.{i}"
    if f.values is not None:
        if f.start is not None or f.low is not None:
            raise _bad(f"{path}.values", f"factor {f.field}: give a list or a range, not both")
        return list(dict.fromkeys(f.values))
    if f.start is None or f.stop is None or f.step is None:
        raise _bad(f"{path}.step", f"factor {f.field}: a grid takes a list (values) or a range "
                                   "(start, stop and step)")
    try:
        return range_points(f.start, f.stop, f.step, max_points)
    except Invalid as exc:
        raise _bad(f"{path}.{exc.errors[0]['path']}", f"factor {f.field}: {exc.message}") from exc


def _bounds(f: Factor, i: int) -> tuple[float, float]:
    if f.low is None or f.high is None or not f.low < f.high:
        raise _bad(f"factors.{i}.high", f"factor {f.field}: random and lhs draw within bounds: "
                                        f"give low < high (got {f.low} and {f.high})")
    return f.low, f.high


def _drawn(design: SweepDesign, integer: list[bool], max_points: int) -> list[list[float]]:
    n = design.samples
    if n is None or n > max_points:
        raise _bad("samples", f"{design.method} needs samples, 1 to {max_points} (the batch "
                              f"limit), got {n}")
    bounds = [_bounds(f, i) for i, f in enumerate(design.factors)]
    lows, highs = np.array([b[0] for b in bounds]), np.array([b[1] for b in bounds])
    if design.method == "lhs":
        from scipy.stats import qmc  # here: scipy.stats costs ~0.8 s to import, in every
        # process that serves the app, and only a Latin hypercube design uses it

        unit = qmc.LatinHypercube(d=len(bounds), seed=design.seed).random(n)
    else:
        unit = np.random.default_rng(design.seed).random((n, len(bounds)))
    raw = lows + unit * (highs - lows)
    digits = [max(decimals(lo), decimals(hi)) + DRAW_DIGITS for lo, hi in bounds]
    return [[float(round(v)) if integer[k] else round(float(v), digits[k])
             for k, v in enumerate(row)] for row in raw]


def expand(design: SweepDesign, max_points: int) -> DesignExpanded:
    """Every cell of the design as a validated spec."""
    kind = design.base.kind
    allowed = numeric_fields(kind)
    names = [f.field for f in design.factors]
    for i, name in enumerate(names):
        if name not in allowed:
            raise _bad(f"factors.{i}.field", f"{name!r} is not a number of the {kind} "
                                             f"experiment; vary one of: {', '.join(allowed)}")
        if name in names[:i]:
            raise _bad(f"factors.{i}.field", f"{name} is varied twice: one factor per field")
    base = design.base.model_dump()
    integer = [type(base[n]) is int for n in names]
    if design.method == "grid":
        axes = [_grid_values(f, i, max_points) for i, f in enumerate(design.factors)]
        count = math.prod(len(a) for a in axes)
        if count > max_points:
            sizes = " × ".join(f"{len(a)} {n}" for a, n in zip(axes, names, strict=True))
            raise _bad("factors", f"the grid has {sizes} = {count} cells, more than "
                                  f"{max_points} (the batch limit): use fewer values")
        points = [list(p) for p in itertools.product(*axes)]
    else:
        points = _drawn(design, integer, max_points)
    items = []
    for c, point in enumerate(points):
        values = {n: int(v) if integer[k] else v for k, (n, v) in enumerate(zip(names, point,
                                                                               strict=True))}
        for k, name in enumerate(names):
            if integer[k] and not float(point[k]).is_integer():
                raise _bad(f"factors.{k}", f"{name} takes whole numbers, got {point[k]:g}")
        if values.get("target_angle_rad") == 0:
            raise _bad(f"factors.{names.index('target_angle_rad')}",
                       f"cell {c + 1} is a 0 rad move, which does not move the arm")
        try:
            spec = SPEC_ADAPTER.validate_python({**base, **values})
        except ValidationError as exc:
            err = exc.errors()[0]
            field = str(err["loc"][0]) if err["loc"] else names[0]
            k = names.index(field) if field in names else 0
            raise _bad(f"factors.{k}", f"{field} = {values.get(field, '?')} (cell {c + 1} of "
                                       f"the design): {err['msg']}") from exc
        items.append(spec.model_dump())
    return DesignExpanded(fields=names, points=points, items=items, count=len(items))
