"""Red team, issue 14: a calibration must only tighten the interlock and the rig's supervisor.

DEFECT, fixed (safety, high; FIXED by the lead in d918ac7, the tests pass since):
``speed_limit_for`` turns an impact test's planned speed [m/s] into the
rig supervisor's hub limit [rad/s] with the *active calibration's* ``total_length_m`` (a
fittable parameter, ``FITTABLE`` includes every ``RigParams`` field but K_min/K_max). A
calibration that puts the link at half its length doubles the trip speed the rig is sent, and
the interlock's "nominal model must pass too" check is run against that doubled limit, so it
cannot catch it. The limit must be the smaller of the nominal and the calibrated conversion.
"""

from __future__ import annotations

from dataclasses import replace

import pytest

from vsl.params import RigParams
from vsl.twin import RigModel
from vsl_lab.rig.base import RigLimits
from vsl_lab.services.validation import NOMINAL, ActiveModel, speed_limit_for
from vsl_lab.specs import ImpactSpec

SHORT = ActiveModel(7, RigModel(replace(RigParams(), total_length_m=0.155,
                                        flexible_length_m=0.11)))
SLIGHTLY_SHORT = ActiveModel(9, RigModel(replace(RigParams(), total_length_m=0.25)))
LONG = ActiveModel(8, RigModel(replace(RigParams(), total_length_m=0.40)))


@pytest.mark.parametrize("speed", [0.31, 0.8])
@pytest.mark.parametrize("model", [SHORT, SLIGHTLY_SHORT], ids=["L=0.155", "L=0.25"])
def test_a_calibrated_shorter_link_does_not_raise_the_impact_trip_speed(
        speed: float, model: ActiveModel) -> None:
    """FIXED in d918ac7 (failed before).
    the supervisor's limit for an impact doubles (1.05 → 2.1 rad/s at 0.31 m/s) once a
    calibration with total_length_m = 0.155 is active (+24 % at 0.25 m, a spec the interlock
    then accepts: check_spec passes ImpactSpec() on that model)."""
    spec = ImpactSpec(impact_speed_m_s=speed)
    nominal = speed_limit_for(spec, RigLimits(), 0.01, model=NOMINAL)
    calibrated = speed_limit_for(spec, RigLimits(), 0.01, model=model)
    assert calibrated.trip_rad_s <= nominal.trip_rad_s * (1 + 1e-9), (nominal, calibrated)


def test_a_calibrated_longer_link_may_tighten_it() -> None:
    """HOLDS (control): a longer calibrated link lowers the trip speed, as a tightening should."""
    spec = ImpactSpec()
    nominal = speed_limit_for(spec, RigLimits(), 0.01, model=NOMINAL)
    assert speed_limit_for(spec, RigLimits(), 0.01, model=LONG).trip_rad_s < nominal.trip_rad_s
