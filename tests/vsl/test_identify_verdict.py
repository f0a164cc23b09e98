"""A fit says when it is wrong (issue 23): the lack-of-fit verdict, and held-out scores.

Oracles: the truth the runs were simulated with. A fit that frees every hidden parameter must
leave residuals at the sensors' noise (ratio ≈ 1 on every channel, no lack of fit); one that
cannot free the hidden difference (hub inertia +10 %, not fitted) must be flagged, naming the
channel. Held out, a model must predict runs from its own truth better than the nominal rig,
and a wrong one worse.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from tests.vsl.test_identify import IMP, NOMINAL, excite
from vsl.holdout import score_holdout
from vsl.identification import LACK_OF_FIT_RATIO, fit_verdict, sensor_noise
from vsl.identify import identify
from vsl.sensors import SensorNoise, measure
from vsl.sim import MotionExperiment, simulate_motion
from vsl.twin import RigModel

HEAVY = replace(NOMINAL, payload_mass_kg=0.10, link_damping_nms_per_rad=0.0152)


@pytest.fixture(scope="module")
def heavy_runs():
    return excite(HEAVY, IMP, (600.0, 3900.0), seed=21)


def test_a_fit_that_frees_the_hidden_parameters_shows_no_lack_of_fit(heavy_runs) -> None:
    res = identify(heavy_runs, params=NOMINAL, imperfections=IMP)
    assert res.lack_of_fit is False, res.summary()
    assert not [w for w in res.warnings if "lack of fit" in w]
    for c, ratio in res.noise_ratio.items():
        assert ratio is not None and 0.8 < ratio < 1.25, (c, ratio)  # the noise, no more
    # σ is the sensors' stated noise (the oracle: SensorNoise and the runs' gauge noise)
    step = 2 * np.pi / SensorNoise().encoder_counts_per_rev
    assert res.noise_sigma["q1_rad"] >= step / np.sqrt(12)
    assert res.noise_sigma["torque_nm"] >= SensorNoise().torque_noise_nm
    assert res.noise_sigma["tip_deflection_m"] >= IMP.strain_gauge_noise_m


def test_an_unfitted_hub_inertia_is_a_lack_of_fit_naming_the_channel() -> None:
    truth = replace(NOMINAL, motor_inertia_kg_m2=1.1 * NOMINAL.motor_inertia_kg_m2)
    runs = excite(truth, IMP, (600.0, 3900.0), seed=22)
    res = identify(runs, params=NOMINAL, imperfections=IMP)  # the default fit: no inertia
    assert res.lack_of_fit is True
    ratio = res.noise_ratio["q1_rad"]
    assert ratio is not None and ratio > LACK_OF_FIT_RATIO
    assert any(w.startswith("lack of fit on q1_rad") for w in res.warnings), res.warnings
    assert "lack of fit: YES" in res.summary()


def test_the_papers_motion_test_can_be_fitted_and_scored_on_held_out_excitation() -> None:
    """The paper's motion test (PDESODF: the ESO feeds the encoder's steps back into the
    torque) is fitted with no false lack of fit: the verdict allows for the encoder's steps
    through the loop. Held out, an excitation run is predicted better than by the nominal."""
    runs = [measure(simulate_motion(MotionExperiment(seed=i, settle_s=0.3), HEAVY,
                                    controller_params=NOMINAL), seed=i + 10) for i in range(2)]
    res = identify(runs, fit=("payload_mass_kg", "coulomb_friction_nm"), params=NOMINAL,
                   imperfections=IMP)
    assert res.lack_of_fit is False, res.summary()
    est, se = res.estimates["payload_mass_kg"], res.stderr["payload_mass_kg"]
    assert abs(est - 0.10) < 3.5 * se and abs(est - 0.10) < 0.05 * 0.10
    held = excite(HEAVY, IMP, (1200.0,), seed=23)
    score = score_holdout(held, res.model())
    assert not score.worse_than_nominal
    assert score.rms_calibrated["q1_rad"] < 0.5 * score.rms_nominal["q1_rad"]


def test_held_out_scores_flag_a_model_worse_than_nominal(heavy_runs) -> None:
    right = RigModel(HEAVY)
    score = score_holdout(heavy_runs, right)
    assert not score.worse_than_nominal
    for c in score.rms_calibrated:
        assert score.rms_calibrated[c] <= score.rms_nominal[c]
    # runs of the nominal rig: the heavy model is the wrong one, the nominal exact
    nominal_runs = excite(NOMINAL, IMP, (1200.0,), seed=24)
    wrong = score_holdout(nominal_runs, right)
    assert wrong.worse_than_nominal and "q1_rad" in wrong.worse_channels
    assert wrong.to_dict()["worse_than_nominal"] is True


def test_held_out_rms_of_the_fit_runs_is_the_fits_own_residual(heavy_runs) -> None:
    """Two computations of one number: score_holdout on the fitted runs at the start model
    equals identify's initial residual RMS."""
    res = identify(heavy_runs, fit=("coulomb_friction_nm",), params=HEAVY, imperfections=IMP,
                   max_evaluations=1, encoder_replicates=0)
    score = score_holdout(heavy_runs, RigModel(HEAVY))
    for c, rms in res.initial_residual_rms.items():
        assert score.rms_calibrated[c] == pytest.approx(rms, rel=1e-9)


def test_the_verdict_judges_only_channels_with_a_stated_noise() -> None:
    sigma = sensor_noise(("q1_dot_rad_s", "tip_deflection_m", "q1_ref_rad"),
                         SensorNoise(velocity_noise_rad_s=0.01), [(0.0, 100), (0.0, 50)])
    assert sigma == {"q1_dot_rad_s": 0.01, "tip_deflection_m": 0.0, "q1_ref_rad": 0.0}
    v = fit_verdict({"q1_dot_rad_s": 0.019, "tip_deflection_m": 1.0}, sigma)
    assert v.lack_of_fit is False and v.noise_ratio["tip_deflection_m"] is None
    assert any("tip_deflection_m: no sensor noise" in w for w in v.warnings)
    v = fit_verdict({"q1_dot_rad_s": 0.021}, sigma)
    assert v.lack_of_fit is True and v.noise_ratio["q1_dot_rad_s"] == pytest.approx(2.1)
    # the closed loop's share adds in quadrature: 0.021 against √(0.01² + 0.01²) passes
    assert fit_verdict({"q1_dot_rad_s": 0.021}, sigma, {"q1_dot_rad_s": 0.01}).lack_of_fit is False
    assert sensor_noise(("tip_deflection_m",), SensorNoise(), [(3e-6, 100), (4e-6, 100)]) \
        == {"tip_deflection_m": pytest.approx(np.sqrt((9e-12 + 16e-12) / 2))}
