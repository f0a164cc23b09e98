"""The contact law identified from impact runs (issue 23 item 4), and checked on held-out ones.

Oracles: the hidden law the runs were simulated with (stiffness ×1.3, exponent +0.1,
restitution +0.1 from the calibrated defaults), recorded through noisy sensors. The fit must
recover it within a stated tolerance with the truth inside 3 standard errors, leave residuals
at the sensors' stated noise, and reproduce held-out impacts' peak force and HIC15 — which the
uncalibrated default law must not. A law of the wrong form (the exponent held at a value the
truth does not have) must be flagged as a lack of fit.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from vsl._validate import InvalidParameter
from vsl.contact import CONTACTS, ContactLaw
from vsl.contact_holdout import HOLDOUT_RATIO, check_contact_holdout
from vsl.identify_contact import CONTACT_CHANNELS, _prepare, identify_contact
from vsl.impact import IMPACT_CHANNELS, ImpactExperiment, ImpactResult, simulate_impact
from vsl.impact_sensors import ImpactSensorNoise, measure_impact
from vsl.params import RigParams


def hidden(covering: str) -> ContactLaw:
    law = CONTACTS[covering]
    return replace(law, stiffness=1.3 * law.stiffness, exponent=law.exponent + 0.1,
                   restitution=law.restitution + 0.1)


def impact(covering: str, speed: float, mode: str, seed: int,
           law: ContactLaw | None = None, noisy: bool = True) -> ImpactResult:
    exp = ImpactExperiment(link_mode=mode, covering=covering, impact_speed_m_s=speed,  # type: ignore[arg-type]
                           contact=hidden(covering) if law is None else law, seed=seed,
                           force_threshold_n=2.0 if covering == "foam" else 5.0)
    run = simulate_impact(exp)
    return measure_impact(run, seed=1000 + seed) if noisy else run


@pytest.fixture(scope="module", params=["rigid", "foam"])
def fitted(request: pytest.FixtureRequest):
    covering = request.param
    runs = [impact(covering, 0.2, "VSL", 1), impact(covering, 0.4, "CSL", 2)]
    return covering, runs, identify_contact(runs, covering)


def test_the_hidden_law_is_recovered_within_its_standard_errors(fitted) -> None:
    covering, _, res = fitted
    truth = hidden(covering)
    assert res.success, res.message
    tolerance = {"stiffness": 0.03 * truth.stiffness, "exponent": 0.01, "restitution": 0.01}
    for name in ("stiffness", "exponent", "restitution"):
        true_value = getattr(truth, name)
        error = res.estimates[name] - true_value
        assert abs(error) <= tolerance[name], (name, res.estimates[name], true_value)
        assert 0 < res.stderr[name] and abs(error) <= 3 * res.stderr[name], (
            name, error, res.stderr[name])
    assert res.law == replace(CONTACTS[covering], stiffness=res.estimates["stiffness"],
                              exponent=res.estimates["exponent"],
                              restitution=res.estimates["restitution"])


def test_the_residuals_are_the_sensors_noise_and_no_lack_of_fit(fitted) -> None:
    _, runs, res = fitted
    noise = ImpactSensorNoise()
    assert res.lack_of_fit is False, res.summary()
    for c in CONTACT_CHANNELS:
        assert res.noise_sigma[c] == pytest.approx(noise.sigma(c))
        ratio = res.noise_ratio[c]
        assert ratio is not None and 0.8 < ratio < 1.25, (c, ratio)
    # the start law (the calibrated default) is far from these runs
    assert res.initial_residual_rms["contact_force_n"] > 10 * noise.force_noise_n
    # the fitted impact speeds are the runs' planned ones (the approach tracks its plan)
    for run, v in zip(runs, res.impact_speed_m_s, strict=True):
        assert v == pytest.approx(run.experiment.impact_speed_m_s, rel=0.01)


def test_held_out_impacts_are_reproduced_by_the_fitted_law_not_the_default(fitted) -> None:
    covering, _, res = fitted
    held = [impact(covering, 0.31, "VSL", 3), impact(covering, 0.31, "CSL", 4)]
    check = check_contact_holdout(held, res)
    assert check.reproduced, check.to_dict()
    for imp, run in zip(check.impacts, held, strict=True):
        assert imp["peak_force_n"].recorded == pytest.approx(
            float(np.max(run.contact_force_n)))
        for f in imp.values():
            assert f.ratio <= HOLDOUT_RATIO
    default = check_contact_holdout(held, CONTACTS[covering])
    assert not default.reproduced
    assert all(f.ratio > 10 for imp in default.impacts for f in imp.values())


def test_a_law_of_the_wrong_form_is_a_lack_of_fit(fitted) -> None:
    covering, runs, _ = fitted
    wrong = replace(CONTACTS[covering], exponent=1.0 if covering == "rigid" else 1.5)
    res = identify_contact(runs, covering, fit=("stiffness", "restitution"), start=wrong)
    assert res.fit == ("stiffness", "restitution")
    assert res.law.exponent == wrong.exponent
    assert res.lack_of_fit is True
    assert any(w.startswith("lack of fit on contact_force_n") and "fit the exponent" in w
               for w in res.warnings), res.warnings


def test_the_open_loop_impact_replays_the_simulated_run_exactly() -> None:
    """Two code paths: the closed-loop impact simulation and the fit's open-loop replay of its
    recorded torque from its recorded state agree sample by sample (no noise, the true law)."""
    law = hidden("rigid")
    run = impact("rigid", 0.31, "CSL", 5, noisy=False)
    cols = [IMPACT_CHANNELS.index(c) for c in CONTACT_CHANNELS]
    prepared = _prepare(run, 0, RigParams(), ImpactSensorNoise(), cols)
    # the true state at the window's start, found where the window starts in the record
    rows = np.asarray(run.data, dtype=np.float64)
    start = int(np.flatnonzero(np.all(rows[:, cols] == prepared.meas[0], axis=1))[0])
    state = rows[start, [IMPACT_CHANNELS.index(c) for c in
                         ("q1_rad", "q2_rad", "q1_dot_rad_s", "q2_dot_rad_s")]]
    model = prepared.simulate(np.array([np.log(law.stiffness), law.exponent,
                                        law.restitution]), state)
    scale = np.max(np.abs(prepared.meas), axis=0)
    assert np.max(np.abs(model - prepared.meas) / scale) < 1e-4  # float32 records


def test_errors_name_the_argument() -> None:
    rigid = impact("rigid", 0.31, "VSL", 6)
    with pytest.raises(InvalidParameter) as err:
        identify_contact([rigid], "foam")
    assert err.value.name == "runs" and "'rigid' covering" in str(err.value)
    with pytest.raises(InvalidParameter) as err:
        identify_contact([rigid], "rigid", fit=("damping",))
    assert err.value.name == "fit"
    with pytest.raises(InvalidParameter) as err:
        identify_contact([], "rigid")
    assert err.value.name == "runs"
    with pytest.raises(InvalidParameter) as err:
        identify_contact([rigid], "silk")
    assert err.value.name == "covering"
