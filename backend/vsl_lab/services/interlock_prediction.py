"""The safety interlock's prediction of one spec (layer 1 of DESIGN.md's safety layers).

It does not trust the planned VC alone: it simulates the spec on the rig's model (its active
calibration's, then the nominal one's) and refuses it when the *predicted* closed-loop peak
speed of the hub or the tip exceeds the spec's limit (:mod:`vsl_lab.services.speed_limits`),
or when the sampled closed loop is unstable at either end of the spec's stiffness range
(``vsl.stability``). An impact test's whole impact is predicted too: what follows the first
contact must be bounded as well (:mod:`vsl_lab.services.impact_interlock`).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import fields, replace
from functools import lru_cache

import numpy as np

from vsl import InvalidParameter
from vsl.control import ControllerGains, ControllerKind
from vsl.impact import Approach, ImpactExperiment, run_approach
from vsl.params import RigParams
from vsl.sim import Imperfections, MotionExperiment
from vsl.stability import closed_loop_spectral_radius
from vsl.stepper import PeakSpeeds, peak_speeds, peaks_of
from vsl.stiffness import link_stiffness_from_pressure
from vsl.twin import RigModel
from vsl_lab.rig.base import RigLimits
from vsl_lab.services.impact_interlock import impact_problem
from vsl_lab.services.speed_limits import NOMINAL, NOMINAL_PARAMS, ActiveModel
from vsl_lab.specs import ImpactSpec, MotionSpec, to_core

Problem = tuple[str, str] | None
"""(field, message) of a refused spec, None if the interlock accepts it."""


def interlock(spec: MotionSpec | ImpactSpec, limit_rad_s: float,
              model: ActiveModel | None = None, *,
              max_contact_force_n: float = RigLimits().max_contact_force_n,
              ) -> tuple[str, str] | None:
    """(field, message) if the predicted run is unstable or faster than ``limit_rad_s`` on
    ``model`` (None: the nominal one; its plant, the controller built on the nominal rig)
    or on the nominal model; for an impact, also if what follows the first contact breaks a
    bound of :func:`impact_problem`."""
    model = model or NOMINAL
    return predict(spec.model_dump_json(exclude={"realtime"}), type(spec), limit_rad_s,
                    model.key, model.calibration_id, max_contact_force_n)


def predict(key: str, kind: type[MotionSpec] | type[ImpactSpec], limit_rad_s: float,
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


def warm_up(spec: MotionSpec | ImpactSpec) -> None:
    """Predict ``spec`` once, uncached, so that this process has loaded every compiled loop
    the predictions run (numba loads them from its cache on their first call)."""
    _interlock.__wrapped__(spec.model_dump_json(exclude={"realtime"}), type(spec), math.inf)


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
        return peak_speeds(exp, params, controller_params=NOMINAL_PARAMS)

    unstable = _unstable(motion)  # first: an unstable loop's impact says nothing of the cut
    if unstable is not None:
        return "gains", unstable
    approach = None
    if isinstance(core, ImpactExperiment):
        if model.model is not None:
            core = replace(core, imperfections=motion.imperfections)
            law = model.model.contacts.get(core.covering)
            if law is not None and core.contact is None:
                # the identified law; the nominal model's prediction (the default law) must
                # pass as well (_predict), so it tightens the interlock, never loosens it
                core = replace(core, contact=law)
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
    if params != NOMINAL_PARAMS or not motion.imperfections.pressure_lag_s > 0 or \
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
