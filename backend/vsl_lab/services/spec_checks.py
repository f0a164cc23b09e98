"""Checks of a spec before it is queued (and again when it starts): the rig's limits, the size
of the run, and (``simulate=True``) the interlock's prediction."""

from __future__ import annotations

import math
from dataclasses import dataclass

from vsl import InvalidParameter
from vsl.excitation import excitation_duration_s
from vsl.planning import plan_rest_to_rest
from vsl.sim import MotionExperiment
from vsl_lab.errors import ErrorCode, Invalid
from vsl_lab.rig.base import RigLimits
from vsl_lab.rig.limit_checks import limit_errors
from vsl_lab.services.interlock_prediction import interlock
from vsl_lab.services.speed_limits import NOMINAL, ActiveModel, motion_limit_rad_s, speed_limit_for
from vsl_lab.specs import ExcitationSpec, ImpactSpec, MotionSpec, to_core

_CONTROL_RATE_HZ = MotionExperiment().control_rate_hz


@dataclass(frozen=True)
class RunBounds:
    """Largest run the lab accepts (settings ``max_run_duration_s``, ``max_samples_per_run``),
    and the most run time one submission may ask for (``max_submission_run_s``): the
    interlock simulates every spec, so this bounds the work one request can cause."""

    max_duration_s: float = 120.0
    max_samples: int = 1_000_000
    max_submission_s: float = 7200.0


def check_submission_size(specs: list[MotionSpec | ImpactSpec],
                          bounds: RunBounds | None = None) -> None:
    """Refuse a submission whose motions add up to more than ``max_submission_s`` of run time."""
    bounds = bounds or RunBounds()
    total = sum(_duration_s(s) for s in specs if isinstance(s, MotionSpec))
    if total > bounds.max_submission_s:
        message = (f"the motions of this submission add up to {total:.0f} s of run time; one "
                   f"submission may ask for at most {bounds.max_submission_s:g} s: split it "
                   "into several batches")
        raise Invalid(message, [{"path": "items", "message": message}])


def check_spec(spec: MotionSpec | ImpactSpec, limits: RigLimits, hic_max: float,
               prefix: str = "", bounds: RunBounds | None = None,
               simulate: bool = True, model: ActiveModel | None = None) -> None:
    """Raise :class:`Invalid` (422) naming the field if the rig must not run ``spec``
    (``simulate=False``: everything but the interlock's simulation), predicting with ``model``
    (the lab's active calibration, ``Lab.models``; None: the nominal model)."""
    model = model or NOMINAL
    errors = limit_errors(spec, limits, prefix)
    if isinstance(spec, ExcitationSpec):
        if spec.f_max_hz < spec.f_min_hz:
            errors.append({"path": f"{prefix}f_max_hz", "message": (
                f"f_max_hz ({spec.f_max_hz:g}) must be ≥ f_min_hz ({spec.f_min_hz:g})")})
    if isinstance(spec, MotionSpec):
        limit = motion_limit_rad_s(spec, limits, hic_max, model)
        if spec.v_max_rad_s > limit:
            errors.append({"path": f"{prefix}v_max_rad_s",
                           "message": f"v_max_rad_s = {spec.v_max_rad_s:g} rad/s exceeds the "
                                      f"HIC-derived limit {limit:.4f} rad/s (eq. 62, HIC_max = "
                                      f"{hic_max:g}, at this run's stiffness, for "
                                      f"{model.name})"})
        errors += _size_errors(spec, bounds or RunBounds(), prefix)
    if errors:
        raise Invalid(errors[0]["message"], errors)
    try:
        to_core(spec)
    except Invalid as exc:
        raise Invalid(exc.message, [{"path": f"{prefix}{e['path']}", "message": e["message"]}
                                    for e in exc.errors]) from exc
    if simulate:
        _check_interlock(spec, limits, hic_max, prefix, model)


def _check_interlock(spec: MotionSpec | ImpactSpec, limits: RigLimits, hic_max: float,
                     prefix: str, model: ActiveModel) -> None:
    limit = speed_limit_for(spec, limits, hic_max, model=model).hub_rad_s
    problem = interlock(spec, limit, model, max_contact_force_n=limits.max_contact_force_n)
    if problem is not None:
        path, message = problem
        raise Invalid(message, [{"path": f"{prefix}{path}", "message": message}],
                      code=ErrorCode.INTERLOCK_REFUSED)


def _duration_s(spec: MotionSpec) -> float:
    """Planned move plus settle [s] (inf when the limits are too small to plan at all)."""
    if isinstance(spec, ExcitationSpec):
        try:
            exc = spec.excitation()
            return excitation_duration_s(exc, spec.v_max_rad_s, spec.a_max_rad_s2,
                                         spec.j_max_rad_s3, _CONTROL_RATE_HZ,
                                         spec.settle_s)
        except (Invalid, InvalidParameter):
            return 0.0  # not an excitation at all: check_spec names the field
    try:
        traj = plan_rest_to_rest(spec.target_angle_rad, spec.v_max_rad_s, spec.a_max_rad_s2,
                                 spec.j_max_rad_s3)
    except InvalidParameter:
        return math.inf
    return traj.duration_s + spec.settle_s


def planned_duration_s(spec: MotionSpec | ImpactSpec) -> float:
    """How long the run lasts on the rig [s]: a move (or an excitation) with its settle; an
    impact's record (inf: limits too small to plan a move at all)."""
    return spec.record_s if isinstance(spec, ImpactSpec) else _duration_s(spec)


def _size_errors(spec: MotionSpec, bounds: RunBounds, prefix: str) -> list[dict[str, str]]:
    """A run longer than the bounds (a 35-hour move at 1e-4 rad/s, say) is refused."""
    duration = _duration_s(spec)
    if duration <= bounds.max_duration_s and \
            math.ceil(duration * _CONTROL_RATE_HZ) + 1 <= bounds.max_samples:
        return []
    samples = (f"{math.ceil(duration * _CONTROL_RATE_HZ) + 1} samples"
               if math.isfinite(duration) else "too long to count")
    shorten = ("multisine_s, rest_s, the moves or the stiffness levels"
               if isinstance(spec, ExcitationSpec) else "target_angle_rad or settle_s")
    return [{"path": f"{prefix}v_max_rad_s", "message": (
        f"this run would last {duration:.4g} s ({samples}); the lab runs at most "
        f"{bounds.max_duration_s:g} s and {bounds.max_samples} samples: raise v_max_rad_s, "
        f"a_max_rad_s2 or j_max_rad_s3, or shorten {shorten}")}]
