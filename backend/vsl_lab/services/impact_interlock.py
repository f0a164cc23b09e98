"""The submission interlock of an impact test after its first contact: the whole impact is
predicted, and a spec is refused whose torque cut is not the force threshold's within
:data:`CUT_WITHIN_S`, whose later contacts strike faster than the first, or whose force exceeds
the rig's bound (``RigLimits.max_contact_force_n``).

The rig bounds the same phases on its own (``ImpactExperiment.contact_cut_s`` and
``contact_cut_rad``, see :mod:`vsl.impact`); these checks make sure an accepted spec never
*relies* on those fallbacks.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from vsl.impact import Approach, ImpactExperiment, ImpactResult, impact_after, simulate_impact
from vsl.params import RigParams

CUT_WITHIN_S = 0.01
"""The predicted torque cut must be the force threshold's, at most this long after the first
contact [s] (the rig's own fallback, ``contact_cut_s``, defaults to the same)."""
SECOND_STRIKE_ALLOWANCE = 0.05
"""A later contact may close on the head at most this fraction faster than the planned
impact speed [-]."""


def impact_problem(core: ImpactExperiment, params: RigParams, max_force_n: float,
                   model_name: str, approach: Approach | None = None) -> tuple[str, str] | None:
    """(field, message) if the predicted impact on ``params`` breaks a post-contact bound;
    ``approach``: ``core``'s approach on ``params`` already run (``vsl.impact.run_approach``),
    which every predicted impact then starts from."""
    result = _simulate(core, params, approach)
    m = result.metrics
    reached = m.peak_force_n > core.force_threshold_n
    if m.torque_cut_s is None or not reached or m.torque_cut_s > CUT_WITHIN_S:
        # (a fallback that cuts *earlier* than the threshold would is only safer)
        return _cut_problem(core, params, result, model_name, approach)
    if m.peak_force_n > max_force_n:
        return "impact_speed_m_s", (
            f"the predicted peak contact force is {m.peak_force_n:.4g} N on {model_name}, above "
            f"this rig's bound of {max_force_n:g} N: lower impact_speed_m_s or use the foam "
            "covering")
    closing = later_closing_speed_m_s(result)
    bound = core.impact_speed_m_s * (1 + SECOND_STRIKE_ALLOWANCE)
    if closing > bound:
        return "impact_speed_m_s", (
            f"after the first contact the arm is predicted to close on the head again at "
            f"{closing:.4f} m/s on {model_name}, faster than the planned impact "
            f"({core.impact_speed_m_s:g} m/s + {100 * SECOND_STRIKE_ALLOWANCE:g} %): lower "
            "impact_speed_m_s or force_threshold_n")
    return None


def later_closing_speed_m_s(result: ImpactResult) -> float:
    """Fastest closing speed of the tip on the head after the first contact phase [m/s]
    (0 if there is none)."""
    phases = result.metrics.phases_s
    if not phases:
        return 0.0
    after = result.t > phases[0][1]
    closing = (np.asarray(result.tip_speed_m_s, dtype=np.float64)
               - np.asarray(result.head_velocity_m_s, dtype=np.float64))[after]
    return float(np.max(closing)) if closing.size else 0.0


def _simulate(core: ImpactExperiment, params: RigParams,
              approach: Approach | None) -> ImpactResult:
    return simulate_impact(core, params) if approach is None else impact_after(approach, core)


def _cut_problem(core: ImpactExperiment, params: RigParams, result: ImpactResult,
                 model_name: str, approach: Approach | None) -> tuple[str, str]:
    m = result.metrics
    how = ("nothing cuts the torque" if m.torque_cut_by is None else
           f"the torque is cut by the force threshold only {1e3 * (m.torque_cut_s or 0):.2f} ms "
           "after the first contact" if m.torque_cut_by == "force_threshold" else
           f"only the rig's fallback ({m.torque_cut_by}) cuts the torque, "
           f"{1e3 * (m.torque_cut_s or 0):.2f} ms after the first contact")
    head = (f"the predicted contact force peaks at {m.peak_force_n:.4g} N on {model_name} and "
            f"{how}: the motor would press the head")
    if m.peak_force_n <= core.force_threshold_n:
        works = _threshold_that_works(core, params, m.peak_force_n, approach)
        hint = (f"set force_threshold_n to {works:g} N or less" if works is not None
                else "lower force_threshold_n or raise impact_speed_m_s")
        return "force_threshold_n", f"{head}; {hint}"
    return "detection_delay_s", (
        f"{head}; the threshold {core.force_threshold_n:g} N is crossed, but too late: lower "
        f"detection_delay_s (now {core.detection_delay_s:g} s), or force_threshold_n, so that "
        f"the cut comes within {1e3 * CUT_WITHIN_S:g} ms of the first contact")


def _threshold_that_works(core: ImpactExperiment, params: RigParams, peak_n: float,
                          approach: Approach | None) -> float | None:
    """A force threshold (two significant digits, at most half the predicted peak) whose
    predicted cut passes, or None."""
    if not peak_n > 0:
        return None
    for fraction in (0.5, 0.25):
        value = _round_down(fraction * peak_n)
        if value <= 0:
            continue
        m = _simulate(replace(core, force_threshold_n=value), params, approach).metrics
        if m.torque_cut_by == "force_threshold" and m.torque_cut_s is not None \
                and m.torque_cut_s <= CUT_WITHIN_S:
            return value
    return None


def _round_down(x: float) -> float:
    """``x`` rounded down to two significant digits."""
    scale = 10.0 ** (math.floor(math.log10(x)) - 1)
    return round(math.floor(x / scale + 1e-9) * scale, 12)
