"""The submission interlock as it was before its fast path (issue 20 item 8): a reference the
fast path is compared with, verdict by verdict (``test_interlock_fast_path.py``).

What changed, and so what this module keeps in its old form:

- eq. (18) was inverted by one vectorised Newton iteration over the whole array, stopped when
  every target had converged (``tests.vsl.eq18_reference``, verbatim); the core now runs the
  same iteration compiled;
- an impact's approach move was simulated twice, once up to the contact by
  ``simulate_impact`` and once to its end for the peak speeds (:func:`old_interlock`, the old
  ``interlock_prediction._interlock`` verbatim but for the cache); the fast path runs it once.
"""

from __future__ import annotations

import json
from dataclasses import replace

from vsl._validate import InvalidParameter
from vsl.control import ControllerGains
from vsl.impact import ImpactExperiment
from vsl.params import RigParams
from vsl.sim import Imperfections, MotionExperiment
from vsl.stepper import PeakSpeeds, peak_speeds
from vsl.twin import RigModel
from vsl_lab.rig.base import RigLimits
from vsl_lab.services.impact_interlock import impact_problem
from vsl_lab.services.interlock_prediction import _slower, _unstable
from vsl_lab.services.speed_limits import NOMINAL, ActiveModel
from vsl_lab.specs import ImpactSpec, MotionSpec, to_core

_NOMINAL_PARAMS = RigParams()


def old_interlock(key: str, kind: type[MotionSpec] | type[ImpactSpec], limit_rad_s: float,
                  model_key: str = "", calibration_id: int | None = None,
                  max_contact_force_n: float = RigLimits().max_contact_force_n,
                  ) -> tuple[str, str] | None:
    """``interlock_prediction._interlock`` before the fast path (without its cache)."""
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

    unstable = _unstable(motion)
    if unstable is not None:
        return "gains", unstable
    if isinstance(core, ImpactExperiment):
        if model.model is not None:
            core = replace(core, imperfections=motion.imperfections)
        try:
            problem = impact_problem(core, params, max_contact_force_n, model.name)
        except (FloatingPointError, ValueError, ZeroDivisionError) as exc:
            field = "contact" if spec.contact is not None else "impact_speed_m_s"
            return field, f"the simulator cannot run this impact ({exc}); change {field}"
        if problem is not None:
            return problem
    found = peak(motion)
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


def old_verdict(spec: MotionSpec | ImpactSpec, limit_rad_s: float, model: ActiveModel,
                max_contact_force_n: float) -> tuple[str, str] | None:
    """``validation.interlock`` before the fast path: the active model, then the nominal one."""
    key = spec.model_dump_json(exclude={"realtime"})
    try:
        problem = old_interlock(key, type(spec), limit_rad_s, model.key, model.calibration_id,
                                max_contact_force_n)
        if problem is None and model.key:
            problem = old_interlock(key, type(spec), limit_rad_s,
                                    max_contact_force_n=max_contact_force_n)
        return problem
    except InvalidParameter as exc:
        return exc.name, str(exc)
