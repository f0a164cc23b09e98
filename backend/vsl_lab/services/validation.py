"""Checks of a spec before it is queued (and again when it starts): the rig's limits, the size
of the run, and the safety interlock; one import for what four modules hold:

- :mod:`vsl_lab.services.speed_limits`: eq. (62)'s limit of a spec and the model it is on;
- :mod:`vsl_lab.services.spec_checks`: the checks of one spec (limits, size, interlock);
- :mod:`vsl_lab.services.interlock_prediction`: the interlock's prediction of one spec;
- :mod:`vsl_lab.services.interlock_batch`: a submission of several specs, on a process pool.
"""

from __future__ import annotations

from vsl_lab.services.interlock_batch import (
    TASKS_PER_CHUNK,
    batch_errors,
    check_specs,
    interlock_many,
)
from vsl_lab.services.interlock_prediction import Problem, interlock, warm_up
from vsl_lab.services.spec_checks import (
    RunBounds,
    check_spec,
    check_submission_size,
    planned_duration_s,
)
from vsl_lab.services.speed_limits import (
    DEFAULT_SPEED_MARGIN,
    IMPACT_SPEED_ALLOWANCE,
    NOMINAL,
    ActiveModel,
    motion_limit_rad_s,
    speed_limit_for,
    velocity_limit_rad_s,
)

__all__ = [
    "DEFAULT_SPEED_MARGIN", "IMPACT_SPEED_ALLOWANCE", "NOMINAL", "TASKS_PER_CHUNK",
    "ActiveModel", "Problem", "RunBounds", "batch_errors", "check_spec", "check_specs",
    "check_submission_size", "interlock", "interlock_many", "motion_limit_rad_s",
    "planned_duration_s", "speed_limit_for", "velocity_limit_rad_s", "warm_up",
]
