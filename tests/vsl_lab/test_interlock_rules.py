"""Each rule of the submission interlock, at the unit level, against the core's own prediction
of the peaks (``vsl.stepper.peak_speeds``) with the limit placed between them: a rule weakened
(the tip speed ignored, the nominal model skipped once a calibration is active) fails here."""

from __future__ import annotations

from dataclasses import replace

import pytest

from vsl.params import RigParams
from vsl.stepper import peak_speeds
from vsl.twin import RigModel
from vsl_lab.services.validation import NOMINAL, ActiveModel, interlock
from vsl_lab.specs import MotionSpec, to_core

pytestmark = pytest.mark.safety


def test_the_tip_speed_counts_for_motions() -> None:
    """PD at VC = 1 rad/s: the tip peaks above the hub; a limit between the two refuses."""
    spec = MotionSpec(controller="PD", v_max_rad_s=1.0)
    peaks = peak_speeds(to_core(spec))
    assert peaks.tip_rad_s > peaks.hub_rad_s
    between = 0.5 * (peaks.hub_rad_s + peaks.tip_rad_s)
    problem = interlock(spec, between, NOMINAL)
    assert problem is not None and problem[0] == "v_max_rad_s", problem
    assert f"tip {peaks.tip_rad_s:.4f}" in problem[1]
    assert interlock(spec, peaks.tip_rad_s * 1.001, NOMINAL) is None


def test_the_hub_speed_counts_for_motions() -> None:
    spec = MotionSpec(controller="PDESODF", v_max_rad_s=1.0)
    peaks = peak_speeds(to_core(spec))
    assert peaks.hub_rad_s > peaks.tip_rad_s
    assert interlock(spec, 0.5 * (peaks.hub_rad_s + peaks.tip_rad_s), NOMINAL) is not None


def test_a_calibration_cannot_loosen_the_interlock() -> None:
    """A calibrated arm predicted slower than the nominal one: with the limit between the two
    predictions the spec is still refused (the nominal model is asked too)."""
    spec = MotionSpec(controller="PDESODF", v_max_rad_s=1.0)
    nominal = peak_speeds(to_core(spec)).max_rad_s
    for scale in (1.5, 2.0, 0.6, 0.5):
        model = RigModel(params=replace(RigParams(),
                                        payload_mass_kg=RigParams().payload_mass_kg * scale))
        calibrated = peak_speeds(model.apply(to_core(spec)), model.params,
                                 controller_params=RigParams()).max_rad_s
        if calibrated < nominal - 1e-4:
            break
    else:
        pytest.fail("no payload found whose prediction is below the nominal one")
    limit = 0.5 * (calibrated + nominal)
    active = ActiveModel(3, model)
    problem = interlock(spec, limit, active)
    assert problem is not None, (calibrated, nominal)
    assert "nominal model" in problem[1]
