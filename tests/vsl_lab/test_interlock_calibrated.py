"""The interlock with a calibration active: it can only tighten, never loosen.

An operator activates calibrations; one fitted to doctored runs (a lighter payload, less
friction) must not let through what the nominal model refuses.
"""

from __future__ import annotations

from dataclasses import replace

import pytest

from vsl.params import RigParams
from vsl.safety import SafetyModel
from vsl.stiffness import link_stiffness_from_pressure
from vsl.twin import RigModel
from vsl_lab.errors import Invalid
from vsl_lab.rig.base import RigLimits
from vsl_lab.services.validation import NOMINAL, ActiveModel, check_spec, motion_limit_rad_s
from vsl_lab.specs import MotionSpec

K0 = float(link_stiffness_from_pressure(0.0))
LIGHT = ActiveModel(7, RigModel(replace(RigParams(), payload_mass_kg=0.04)))
HEAVY = ActiveModel(8, RigModel(replace(RigParams(), payload_mass_kg=0.12)))


def test_eq62_takes_the_stricter_of_nominal_and_calibrated():
    spec = MotionSpec()
    nominal = motion_limit_rad_s(spec, RigLimits(), 0.01, NOMINAL)
    assert nominal == pytest.approx(SafetyModel().velocity_limit_rad_s(0.01, K0))
    light_own = SafetyModel.for_rig(LIGHT.params).velocity_limit_rad_s(0.01, K0)
    assert light_own > nominal  # a lighter payload alone would allow more speed...
    assert motion_limit_rad_s(spec, RigLimits(), 0.01, LIGHT) == nominal  # ...but it does not
    heavy = motion_limit_rad_s(spec, RigLimits(), 0.01, HEAVY)
    assert heavy == pytest.approx(SafetyModel.for_rig(HEAVY.params).velocity_limit_rad_s(0.01, K0))
    assert heavy < nominal


def test_a_lighter_calibration_does_not_let_an_overspeed_through():
    limit = SafetyModel().velocity_limit_rad_s(0.01, K0)
    spec = MotionSpec(v_max_rad_s=round(limit, 3))  # at the limit: the prediction overshoots
    with pytest.raises(Invalid) as nominal:
        check_spec(spec, RigLimits(), 0.01, model=NOMINAL)
    assert "nominal model" in nominal.value.message
    with pytest.raises(Invalid) as light:
        check_spec(spec, RigLimits(), 0.01, model=LIGHT)
    assert light.value.errors[0]["path"] == "v_max_rad_s"


def test_a_heavier_calibration_refuses_what_the_nominal_model_accepts():
    spec = MotionSpec(v_max_rad_s=1.0)
    check_spec(spec, RigLimits(), 0.01, model=NOMINAL)  # accepted
    with pytest.raises(Invalid) as heavy:
        check_spec(spec, RigLimits(), 0.01, model=HEAVY)
    assert "calibration 8" in heavy.value.message
