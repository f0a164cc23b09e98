"""What a campaign asks for: a base spec, a search space over its fields, objectives and
constraints over run metrics, a trial budget; checked at creation, each error naming its field."""

from __future__ import annotations

import importlib.util
import typing
from typing import Any, Literal

from pydantic import Field, TypeAdapter, ValidationError, model_validator

from vsl_lab import filters
from vsl_lab.errors import Invalid
from vsl_lab.specs import ExperimentSpec, ImpactSpec, MotionSpec, _Spec, spec_class
from vsl_lab.sweeps import numeric_fields

SPEC: TypeAdapter[MotionSpec | ImpactSpec] = TypeAdapter(ExperimentSpec)
MAX_TRIALS = 1000
METRICS = tuple(name for name in filters.NUMERIC if name not in ("id", "campaign_id", "campaign"))
"""What an objective or a constraint may name: a run's numeric columns (metrics and the
spec's summary fields, e.g. ``impact_speed_m_s``)."""


class Dimension(_Spec):
    """One field of the base spec that the optimiser varies."""

    field: str = Field(min_length=1, max_length=64, description=(
        "a field of the base spec, e.g. v_max_rad_s, or of its gains or imperfections, "
        "e.g. gains.kp"))
    type: Literal["float", "int", "categorical"] = "float"
    low: float | None = Field(None, description="lowest value (float, int), in the field's unit")
    high: float | None = Field(None, description="highest value (float, int)")
    log: bool = Field(False, description="sample on a log scale (low > 0)")
    choices: list[str | float] | None = Field(None, min_length=2, max_length=32,
                                              description="the values (categorical)")


class Objective(_Spec):
    """A run metric to minimise or maximise."""

    metric: str = Field(min_length=1, max_length=64, description="e.g. tip_deflection_rms_mm")
    direction: Literal["minimize", "maximize"] = "minimize"
    of: Literal["run", "paired"] = Field("run", description=(
        "the trial's run, or its paired impact run (see paired_impact)"))


class Constraint(_Spec):
    """A bound on a run metric: ``max`` (metric ≤ max) or ``min`` (metric ≥ min)."""

    metric: str = Field(min_length=1, max_length=64, description="e.g. hic15")
    of: Literal["run", "paired"] = "run"
    max: float | None = None
    min: float | None = None

    @model_validator(mode="after")
    def _one_bound(self) -> Constraint:
        if (self.max is None) == (self.min is None):
            raise ValueError("give exactly one of max and min")
        return self


class CampaignSpec(_Spec):
    """A campaign: ``n_trials`` proposals over ``space``, ``parallel`` of them in flight."""

    name: str = Field("campaign", min_length=1, max_length=128)
    base: ExperimentSpec = Field(description="the experiment; fields not in space keep their "
                                             "values")
    space: list[Dimension] = Field(min_length=1, max_length=16)
    objectives: list[Objective] = Field(min_length=1, max_length=4)
    constraints: list[Constraint] = Field(default_factory=list, max_length=8)
    paired_impact: ImpactSpec | None = Field(None, description=(
        "motion campaigns: also run this impact for each trial, at the trial's stiffness "
        "(VSL: K_min…K_max; constant: CSL at K) and at its cruise tip speed v_max_rad_s × the "
        "arm's length; objectives and constraints with of = paired read it"))
    n_trials: int = Field(ge=1, le=MAX_TRIALS, description="the trial budget")
    parallel: int = Field(2, ge=1, le=16, description="trials in flight at once")
    sampler: Literal["tpe", "gp", "random", "nsga2"] = Field("tpe", description=(
        "Optuna's TPESampler, GPSampler (needs PyTorch: the extra vsl-lab[gp]), "
        "RandomSampler or NSGAIISampler"))
    seed: int = Field(0, ge=0, le=2**31 - 1)
    max_retries: int = Field(1, ge=0, le=3, description=(
        "a trial whose run failed or was interrupted is run again this many times "
        "(a new trial, same parameters)"))


def searchable_fields(kind: str) -> tuple[str, ...]:
    """The number fields a campaign may vary: a sweep's (:func:`numeric_fields`), and those of
    the spec's nested groups (``gains.kp``, ``imperfections.coulomb_friction_nm``)."""
    cls = spec_class(kind)
    nested = [f"{name}.{sub}" for name, f in cls.model_fields.items()
              if isinstance(f.annotation, type) and issubclass(f.annotation, _Spec)
              for sub, g in f.annotation.model_fields.items() if g.annotation in (float, int)]
    return (*numeric_fields(kind), *nested)


def with_params(fields: dict[str, Any], params: dict[str, Any]) -> dict[str, Any]:
    """A spec's fields (``model_dump()``) with ``params`` set, ``gains.kp`` in ``gains``."""
    out = dict(fields)
    for name, value in params.items():
        group, _, sub = name.partition(".")
        if sub:
            out[group] = {**out.get(group, {}), sub: value}
        else:
            out[name] = value
    return out


def _invalid(path: str, message: str) -> Invalid:
    return Invalid(message, [{"path": path, "message": message}])


def _choices(cls: type, field: str) -> tuple[Any, ...] | None:
    """The words of a ``Literal`` field (None: not one)."""
    annotation = cls.model_fields[field].annotation  # type: ignore[attr-defined]
    if typing.get_origin(annotation) is Literal:
        return typing.get_args(annotation)
    return None


def _check_dimension(d: Dimension, i: int, base: MotionSpec | ImpactSpec) -> None:
    cls = spec_class(base.kind)
    path = f"space.{i}"
    if d.type == "categorical":
        words = _choices(cls, d.field) if d.field in cls.model_fields else None
        if words is None and d.field not in numeric_fields(base.kind):
            raise _invalid(f"{path}.field", f"{d.field!r} is not a field of a {base.kind} spec "
                                            "with choices or a number")
        if not d.choices:
            raise _invalid(f"{path}.choices", "a categorical dimension needs choices, e.g. "
                                              "[\"PD\", \"PDESO\"]")
        bad = [c for c in d.choices if words is not None and c not in words]
        if bad:
            raise _invalid(f"{path}.choices", f"{bad[0]!r} is not one of {list(words or [])}")
        return
    if d.field not in searchable_fields(base.kind):
        raise _invalid(f"{path}.field", f"{d.field!r} is not a numeric field of a {base.kind} "
                                        f"spec; one of {', '.join(searchable_fields(base.kind))}")
    if d.low is None or d.high is None:
        raise _invalid(f"{path}.low", "give low and high")
    if not d.low < d.high:
        raise _invalid(f"{path}.high", f"high ({d.high:g}) must be > low ({d.low:g})")
    if d.log and d.low <= 0:
        raise _invalid(f"{path}.low", f"a log dimension needs low > 0, got {d.low:g}")
    if d.type == "int" and (d.low != int(d.low) or d.high != int(d.high)):
        raise _invalid(f"{path}.low", "an int dimension needs whole low and high")
    for end in ("low", "high"):
        value = getattr(d, end)
        try:
            SPEC.validate_python(with_params(base.model_dump(), {
                d.field: int(value) if d.type == "int" else value}))
        except ValidationError as exc:
            raise _invalid(f"{path}.{end}", f"{d.field} = {value:g} is not a valid value: "
                                            f"{exc.errors()[0]['msg']}") from exc


def _check_metric(metric: str, of: str, path: str, spec: CampaignSpec) -> None:
    if metric not in METRICS:
        raise _invalid(f"{path}.metric", f"unknown metric {metric!r}; one of "
                                         f"{', '.join(sorted(METRICS))}")
    if of == "paired" and spec.paired_impact is None:
        raise _invalid(f"{path}.of", "of = paired needs paired_impact (an impact spec)")


def check(spec: CampaignSpec) -> None:
    """Raise :class:`Invalid` naming the field if the campaign cannot be run as asked."""
    if spec.sampler == "gp" and importlib.util.find_spec("torch") is None:
        raise _invalid("sampler", "the gp sampler (Optuna's GPSampler) needs PyTorch, which "
                                  "this lab has not installed (pip install 'vsl-lab[gp]'); "
                                  "use sampler = tpe")
    if spec.paired_impact is not None and spec.base.kind != "motion":
        raise _invalid("paired_impact", "only a motion campaign has a paired impact")
    seen: set[str] = set()
    for i, d in enumerate(spec.space):
        if d.field in seen:
            raise _invalid(f"space.{i}.field", f"{d.field} is in the space twice")
        seen.add(d.field)
        _check_dimension(d, i, spec.base)
    for i, o in enumerate(spec.objectives):
        _check_metric(o.metric, o.of, f"objectives.{i}", spec)
    for i, c in enumerate(spec.constraints):
        _check_metric(c.metric, c.of, f"constraints.{i}", spec)
