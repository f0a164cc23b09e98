"""Checks of a spec before it is queued (and again when it starts): the rig's limits, the size
of the run, and the safety interlock.

The interlock (layer 1 of DESIGN.md's safety layers) does not trust the planned VC alone: it
simulates the spec on the rig's nominal model and refuses it when the *predicted* closed-loop
peak speed of the hub or the tip exceeds the HIC-derived limit (eq. 62), or when the sampled
closed loop is unstable at either end of the spec's stiffness range (``vsl.stability``).
Impact tests strike the dummy head on purpose at their planned speed (bounded by the rig's
``max_impact_speed_m_s``); for them the limit is that planned speed plus
``IMPACT_SPEED_ALLOWANCE``, and the whole impact is predicted too: what follows the first contact
must be bounded as well (:mod:`vsl_lab.services.impact_interlock`).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import Executor, Future
from dataclasses import dataclass, fields, replace
from functools import lru_cache

import numpy as np

from vsl import InvalidParameter
from vsl.control import ControllerGains, ControllerKind
from vsl.excitation import excitation_duration_s
from vsl.impact import Approach, ImpactExperiment, run_approach
from vsl.params import RigParams
from vsl.planning import plan_rest_to_rest
from vsl.safety import SafetyModel
from vsl.sim import Imperfections, MotionExperiment
from vsl.stability import closed_loop_spectral_radius
from vsl.stepper import PeakSpeeds, peak_speeds, peaks_of
from vsl.stiffness import link_stiffness_from_pressure
from vsl.twin import RigModel
from vsl_lab.errors import ErrorCode, Invalid
from vsl_lab.rig.base import RigLimits, SpeedLimit
from vsl_lab.rig.limit_checks import limit_errors
from vsl_lab.services.impact_interlock import impact_problem
from vsl_lab.specs import ExcitationSpec, ImpactSpec, MotionSpec, to_core

_NOMINAL_PARAMS = RigParams()
"""Table 1's rig, built once (its validation costs more than a spec's cheap checks)."""
_CONTROL_RATE_HZ = MotionExperiment().control_rate_hz
IMPACT_SPEED_ALLOWANCE = 0.05
"""An impact test's approach may exceed its planned cruise speed by this fraction [-]."""
DEFAULT_SPEED_MARGIN = 0.05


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


@dataclass(frozen=True)
class ActiveModel:
    """The model of the rig the interlock predicts with: a calibration's, or the nominal one."""

    calibration_id: int | None = None
    model: RigModel | None = None

    def safety(self) -> SafetyModel:
        """Eq. (59)–(62) for this rig (its calibrated tip masses, or Table 1's)."""
        return SafetyModel.for_rig(self.model.params) if self.model else SafetyModel()

    def velocity_limit_rad_s(self, hic_max: float, k_n_per_m: float) -> float:
        """VC of eq. (62) at ``k_n_per_m``: a calibration can lower it, never raise it above
        the nominal model's (an operator cannot loosen the interlock by activating one)."""
        nominal = SafetyModel().velocity_limit_rad_s(hic_max, k_n_per_m)
        if self.model is None:
            return nominal
        try:
            return min(nominal, self.safety().velocity_limit_rad_s(hic_max, k_n_per_m))
        except InvalidParameter:  # not a physical arm (the interlock's prediction refuses)
            return nominal

    @property
    def params(self) -> RigParams:
        return self.model.params if self.model else _NOMINAL_PARAMS

    @property
    def key(self) -> str:
        return json.dumps(self.model.to_dict(), sort_keys=True) if self.model else ""

    @property
    def name(self) -> str:
        return (f"the rig's calibrated model (calibration {self.calibration_id})"
                if self.model else "the rig's nominal model")


NOMINAL = ActiveModel()
"""The nominal model (Table 1): what every function here predicts with when given no model; a
lab passes its active calibration's (``Lab.models``)."""


def velocity_limit_rad_s(hic_max: float, limits: RigLimits,
                         model: ActiveModel | None = None) -> float:
    """VC allowed by eq. (62) for HIC_max at the rig's softest stiffness."""
    return (model or NOMINAL).velocity_limit_rad_s(hic_max, limits.k_min_n_per_m)


def motion_limit_rad_s(spec: MotionSpec, limits: RigLimits, hic_max: float,
                       model: ActiveModel | None = None) -> float:
    """VC of eq. (62) at the stiffness the link has when the spec moves fastest: its constant
    stiffness, or (scheduled, eq. 88) its K_min, never below the rig's K_min nor what eq. (18)
    can reach at 0 Pa. A stiffer link is allowed less speed than the rig's headline limit."""
    if isinstance(spec, ExcitationSpec):  # its stiffest level: the strictest limit
        k = max(spec.stiffness_levels_n_per_m)
    elif spec.stiffness_mode == "constant":
        k = spec.k_constant_n_per_m
    else:
        k = max(spec.k_min_n_per_m, limits.k_min_n_per_m,
                float(link_stiffness_from_pressure(0.0)))
    return (model or NOMINAL).velocity_limit_rad_s(hic_max, k)


def speed_limit_for(spec: MotionSpec | ImpactSpec, limits: RigLimits, hic_max: float,
                    margin: float = DEFAULT_SPEED_MARGIN,
                    params: RigParams | None = None,
                    model: ActiveModel | None = None) -> SpeedLimit:
    """The limit the rig supervises for ``spec``: eq. (62) at the spec's stiffness for motions,
    the planned cruise speed plus the allowance for impact tests (their approach; after the
    contact the torque is cut and the rebound is the collision's)."""
    if isinstance(spec, ImpactSpec):
        # the longer of the nominal and the calibrated arm: the slower hub speed for the
        # planned tip speed (a calibration tightens the limit, never loosens it)
        radius = max((params or (model or NOMINAL).params).total_length_m,
                     _NOMINAL_PARAMS.total_length_m if params is None else 0.0)
        return SpeedLimit(spec.impact_speed_m_s / radius * (1 + IMPACT_SPEED_ALLOWANCE), margin)
    return SpeedLimit(motion_limit_rad_s(spec, limits, hic_max, model), margin)


def check_specs(specs: list[MotionSpec | ImpactSpec], limits: RigLimits, hic_max: float,
                batch: bool = False, bounds: RunBounds | None = None, *,
                executor: Executor | None = None, model: ActiveModel | None = None) -> None:
    """:func:`check_spec` for a submission: first the cheap checks of every item, then the
    interlock's simulations, so that a bad item refuses a batch before any work is done. The
    simulations of distinct specs run on ``executor`` (default: in this thread); the first
    refused item, in the batch's order, is the error, as if they had run one after another.
    ``model``: the lab's active calibration (``Lab.models``; None: the nominal model)."""
    prefixes = [f"items.{i}." if batch else "" for i in range(len(specs))]
    model = model or NOMINAL
    for spec, prefix in zip(specs, prefixes, strict=True):
        check_spec(spec, limits, hic_max, prefix, bounds, simulate=False, model=model)
    problems = interlock_many(specs, limits, model, hic_max, executor=executor)
    for problem, prefix in zip(problems, prefixes, strict=True):
        if problem is not None:
            path, message = problem
            raise Invalid(message, [{"path": f"{prefix}{path}", "message": message}],
                          code=ErrorCode.INTERLOCK_REFUSED)


def batch_errors(specs: Sequence[MotionSpec | ImpactSpec], limits: RigLimits, hic_max: float,
                 bounds: RunBounds | None = None, *, model: ActiveModel | None = None,
                 executor: Executor | None = None,
                 progress: Callable[[int], None] | None = None) -> list[list[dict[str, str]]]:
    """Every item's errors (``[]``: accepted), each ``{"path": "items.<i>.<field>", ...}``:
    the checks of :func:`check_spec` on each item, the interlock's predictions of those that
    pass them on ``executor`` (sent as soon as a chunk of them has passed, so that the pool
    works while the rest are checked); ``progress(n)``: n of ``specs`` have their verdict so
    far."""
    model = model or NOMINAL
    errors: list[list[dict[str, str]]] = [[] for _ in specs]
    passed: list[int] = []

    def tasks() -> Iterator[_Task]:
        for i, spec in enumerate(specs):
            try:
                check_spec(spec, limits, hic_max, f"items.{i}.", bounds, simulate=False,
                           model=model)
            except Invalid as exc:
                errors[i] = list(exc.errors)
                continue
            passed.append(i)
            yield _task(spec, limits, hic_max, model)

    problems = _predict_all(tasks(), executor, None if progress is None else (
        lambda n: progress(len(specs) - len(passed) + n)))
    for i, problem in zip(passed, problems, strict=True):
        if problem is not None:
            errors[i] = [{"path": f"items.{i}.{problem[0]}", "message": problem[1]}]
    if progress is not None:
        progress(len(specs))
    return errors


Problem = tuple[str, str] | None
"""(field, message) of a refused spec, None if the interlock accepts it."""
_Task = tuple[str, type, float, str, int | None, float]
"""One interlock prediction: the spec's JSON and class, the limit, the model and its id,
the force bound (what :func:`_predict` reads; small and picklable, for a process pool)."""
TASKS_PER_CHUNK = 4
"""Predictions one executor task runs (fewer tasks, less pickling; enough of them in flight
to keep every worker busy to the end of a batch and to report progress)."""


def interlock_many(specs: Sequence[MotionSpec | ImpactSpec], limits: RigLimits,
                   model: ActiveModel, hic_max: float, *, executor: Executor | None = None,
                   progress: Callable[[int], None] | None = None) -> list[Problem]:
    """:func:`interlock` of every spec at its :func:`speed_limit_for` limit, in order: each
    distinct spec is predicted once (on ``executor``, if given), and ``progress(n)`` is told
    how many of ``specs`` have their verdict so far."""
    return _predict_all((_task(spec, limits, hic_max, model) for spec in specs), executor,
                        progress)


def _predict_all(tasks: Iterable[_Task], executor: Executor | None,
                 progress: Callable[[int], None] | None) -> list[Problem]:
    """:func:`_predict` of every task, in order, each distinct one once: on ``executor`` a
    chunk is sent as soon as it is full (in this thread when there is no executor, or no more
    than one distinct task)."""
    order: list[_Task] = []
    counts: dict[_Task, int] = {}
    chunks: list[list[_Task]] = [[]]
    futures: list[Future[list[Problem]]] = []
    for task in tasks:
        order.append(task)
        counts[task] = counts.get(task, 0) + 1
        if counts[task] > 1:
            continue
        if len(chunks[-1]) == TASKS_PER_CHUNK:
            if executor is not None:
                futures.append(executor.submit(_predict_chunk, chunks[-1]))
            chunks.append([])
        chunks[-1].append(task)
    if not chunks[-1]:
        chunks.pop()
    elif executor is not None and (futures or len(chunks[-1]) > 1):
        futures.append(executor.submit(_predict_chunk, chunks[-1]))
    results: Iterable[list[Problem]] = (
        (f.result() for f in futures) if futures else map(_predict_chunk, chunks))
    found: dict[_Task, Problem] = {}
    done = 0
    for chunk, problems in zip(chunks, results, strict=True):
        for task, problem in zip(chunk, problems, strict=True):
            found[task] = problem
            done += counts[task]
        if progress is not None:
            progress(done)
    return [found[task] for task in order]


def warm_up(spec: MotionSpec | ImpactSpec) -> None:
    """Predict ``spec`` once, uncached, so that this process has loaded every compiled loop
    the predictions run (numba loads them from its cache on their first call)."""
    _interlock.__wrapped__(spec.model_dump_json(exclude={"realtime"}), type(spec), math.inf)


def _task(spec: MotionSpec | ImpactSpec, limits: RigLimits, hic_max: float,
          model: ActiveModel) -> _Task:
    limit = speed_limit_for(spec, limits, hic_max, model=model).hub_rad_s
    return (spec.model_dump_json(exclude={"realtime"}), type(spec), limit, model.key,
            model.calibration_id, limits.max_contact_force_n)


def _predict_chunk(tasks: list[_Task]) -> list[Problem]:
    return [_predict(*task) for task in tasks]


def _predict(key: str, kind: type[MotionSpec] | type[ImpactSpec], limit_rad_s: float,
             model_key: str, calibration_id: int | None,
             max_contact_force_n: float) -> Problem:
    """What :func:`interlock` answers, from a spec's JSON (see :data:`_Task`)."""
    try:
        problem = _interlock(key, kind, limit_rad_s, model_key, calibration_id,
                             max_contact_force_n)
        if problem is None and model_key:
            # a calibration tightens the interlock, never loosens it: the nominal model's
            # prediction must pass too
            problem = _interlock(key, kind, limit_rad_s,
                                 max_contact_force_n=max_contact_force_n)
        return problem
    except InvalidParameter as exc:  # the core could not even simulate it
        return exc.name, str(exc)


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


def interlock(spec: MotionSpec | ImpactSpec, limit_rad_s: float,
              model: ActiveModel | None = None, *,
              max_contact_force_n: float = RigLimits().max_contact_force_n,
              ) -> tuple[str, str] | None:
    """(field, message) if the predicted run is unstable or faster than ``limit_rad_s`` on
    ``model`` (None: the nominal one; its plant, the controller built on the nominal rig)
    or on the nominal model; for an impact, also if what follows the first contact breaks a
    bound of :func:`impact_problem`."""
    model = model or NOMINAL
    return _predict(spec.model_dump_json(exclude={"realtime"}), type(spec), limit_rad_s,
                    model.key, model.calibration_id, max_contact_force_n)


@lru_cache(maxsize=4096)
def _interlock(key: str, kind: type[MotionSpec] | type[ImpactSpec],
               limit_rad_s: float, model_key: str = "",
               calibration_id: int | None = None,
               max_contact_force_n: float = RigLimits().max_contact_force_n,
               ) -> tuple[str, str] | None:
    spec = kind.model_validate_json(key)
    core = to_core(spec)
    model = ActiveModel(calibration_id, RigModel.from_dict(json.loads(model_key))) \
        if model_key else NOMINAL
    params = model.params
    motion = core.motion_experiment(params) if isinstance(core, ImpactExperiment) else core
    if model.model is not None:
        motion = model.model.apply(motion)

    def peak(exp: MotionExperiment) -> PeakSpeeds:
        return peak_speeds(exp, params, controller_params=_NOMINAL_PARAMS)

    unstable = _unstable(motion)  # first: an unstable loop's impact says nothing of the cut
    if unstable is not None:
        return "gains", unstable
    approach = None
    if isinstance(core, ImpactExperiment):
        if model.model is not None:
            core = replace(core, imperfections=motion.imperfections)
        try:  # the whole impact, contact and after, predicted on this model
            approach = _shared_approach(core, motion, params)
            problem = impact_problem(core, params, max_contact_force_n, model.name, approach)
        except (FloatingPointError, ValueError, ZeroDivisionError) as exc:
            field = "contact" if spec.contact is not None else "impact_speed_m_s"  # type: ignore[union-attr]
            return field, f"the simulator cannot run this impact ({exc}); change {field}"
        if problem is not None:
            return problem
    found = peak(motion) if approach is None else peaks_of(
        np.concatenate([approach.before, approach.stepper.run_to_end()]),
        motion.control_rate_hz, params)
    if found.max_rad_s <= limit_rad_s:
        return None
    what = (f"the predicted closed-loop peak speed is {found.max_rad_s:.4f} rad/s (hub "
            f"{found.hub_rad_s:.4f}, tip {found.tip_rad_s:.4f}) on {model.name}, above "
            f"the limit {limit_rad_s:.4f} rad/s")
    default_imps = Imperfections() if model.model is None else \
        model.model.apply(replace(motion, imperfections=Imperfections())).imperfections
    for field, alt in (("gains", replace(motion, gains=ControllerGains())),
                       ("imperfections", replace(motion, imperfections=default_imps))):
        if alt != motion and peak(alt).max_rad_s <= limit_rad_s:
            return field, f"{what}; with the default {field} it stays below: change {field}"
    if isinstance(core, ImpactExperiment):
        return "impact_speed_m_s", f"{what}; lower impact_speed_m_s or change the gains"
    suggestion = _slower(motion, limit_rad_s, found.max_rad_s, peak)
    hint = (f"lower v_max_rad_s to {suggestion:.3f} or less" if suggestion is not None
            else "change the gains or the trajectory limits")
    return "v_max_rad_s", f"{what}; {hint}"


def _shared_approach(core: ImpactExperiment, motion: MotionExperiment,
                     params: RigParams) -> Approach | None:
    """``core``'s approach run once, for its impact and for the peak speeds of its whole move
    ``motion``, when both predictions would run the same loop from the same start: the move is
    the impact's, the controller is built on the plant's own model (the nominal rig's), and
    the pressure follows its command with a lag (without one the compiled loop takes the
    command as the pressure where a run resumes, so a move split in two would differ)."""
    if params != _NOMINAL_PARAMS or not motion.imperfections.pressure_lag_s > 0 or \
            core.motion_experiment(params) != motion:
        return None
    return run_approach(core, params)


def _unstable(exp: MotionExperiment) -> str | None:
    """A message if the sampled closed loop is unstable at either end of the stiffness range."""
    reachable = float(link_stiffness_from_pressure(0.0))
    if exp.excitation is not None:
        ks = [max(k, reachable) for k in exp.excitation.stiffness_levels_n_per_m]
    elif exp.stiffness_mode == "constant":
        ks = [exp.k_constant_n_per_m]
    else:
        ks = [max(exp.k_min_n_per_m, reachable), exp.k_max_n_per_m]
    default = ControllerGains()
    changed = ", ".join(f"gains.{f.name} = {getattr(exp.gains, f.name)!r}"
                        for f in fields(ControllerGains)
                        if getattr(exp.gains, f.name) != getattr(default, f.name))
    for k in ks:
        rho = _spectral_radius(exp.controller, float(k), exp.control_rate_hz, exp.gains)
        if not rho < 1.0:
            return (f"the sampled closed loop of {exp.controller} is unstable at K_L = {k:g} N/m "
                    f"(spectral radius {rho:.4f} ≥ 1) with {changed or 'these gains'}; the "
                    "paper's gains (kp = 25, kd = 10, eso_gains = [3000, 3e6, 2e9], "
                    "alpha1 = 0.5, alpha2 = 8, slow_manifold = 'with_disturbance') are stable")
    return None


@lru_cache(maxsize=4096)
def _spectral_radius(controller: ControllerKind, k_n_per_m: float, rate_hz: float,
                     gains: ControllerGains) -> float:
    """``closed_loop_spectral_radius`` on the nominal rig, remembered: a pure function of its
    arguments (the sampled loop's Jacobian, no seed, no plant imperfections), and the same few
    controllers, stiffnesses and gains come back with every submission."""
    return closed_loop_spectral_radius(controller, k_n_per_m, rate_hz, gains)


def _slower(exp: MotionExperiment, limit_rad_s: float, peak_rad_s: float,
            peak: Callable[[MotionExperiment], PeakSpeeds]) -> float | None:
    """A v_max_rad_s whose predicted peak stays below the limit (None if none is found)."""
    v = exp.v_max_rad_s
    for _ in range(4):
        v = math.floor(v * limit_rad_s / peak_rad_s * 0.995 * 1000) / 1000
        if v <= 0:
            return None
        peak_rad_s = peak(replace(exp, v_max_rad_s=v)).max_rad_s
        if peak_rad_s <= limit_rad_s:
            return v
    return None
