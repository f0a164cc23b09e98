"""vsl.identify: it recovers hidden parameters from noisy runs, and says what it cannot know.

The oracle is the truth the runs were simulated with: each seeded case hides different values
(friction 50 % above the defaults, a heavier payload, twice the damping, ...), records the runs
through noisy sensors, and fits from the defaults.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy.signal import lfilter

from vsl import InvalidParameter, RigParams
from vsl._fitstats import hac_covariance as _hac_covariance
from vsl._fitstats import null_space_names as _null_space_names
from vsl.excitation import Excitation
from vsl.identify import identify
from vsl.sensors import SensorNoise, measure
from vsl.sim import Imperfections, MotionExperiment, MotionResult, simulate_motion

NOMINAL, IMP = RigParams(), Imperfections()


def excite(truth_p: RigParams, truth_i: Imperfections, levels: tuple[float, ...],
           seed: int, controller: str = "PD") -> list[MotionResult]:
    runs = []
    for i, k in enumerate(levels):
        exp = MotionExperiment(
            controller=controller,  # type: ignore[arg-type]
            excitation=Excitation(stiffness_levels_n_per_m=(k,), multisine_s=2.5, rest_s=0.3),
            v_max_rad_s=1.0, a_max_rad_s2=20.0, j_max_rad_s3=400.0, settle_s=0.3,
            imperfections=truth_i, seed=seed * 10 + i)
        true_run = simulate_motion(exp, truth_p, controller_params=NOMINAL)
        runs.append(measure(true_run, SensorNoise(), seed=seed * 10 + i + 1))
    return runs


CASES = [
    # (seed, payload, damping ×, Coulomb ×, viscous ×); ~11 s each: the first, which moves all
    # four away from the defaults, in `make test`, the others in `make test-slow`
    (1, 0.10, 2.0, 1.5, 1.5),
    pytest.param(2, 0.08, 1.0, 1.0, 1.0, marks=pytest.mark.slow),
    pytest.param(3, 0.12, 0.5, 1.5, 0.6, marks=pytest.mark.slow),
    pytest.param(4, 0.09, 3.0, 0.7, 2.0, marks=pytest.mark.slow),
]


@pytest.mark.parametrize(("seed", "payload", "damp", "coulomb", "viscous"), CASES)
def test_recovers_hidden_parameters_with_honest_errors(
        seed: int, payload: float, damp: float, coulomb: float, viscous: float) -> None:
    truth_p = replace(NOMINAL, payload_mass_kg=payload,
                      link_damping_nms_per_rad=damp * NOMINAL.link_damping_nms_per_rad)
    truth_i = replace(IMP, coulomb_friction_nm=coulomb * IMP.coulomb_friction_nm,
                      viscous_friction_nms_per_rad=viscous * IMP.viscous_friction_nms_per_rad)
    truth = {"payload_mass_kg": truth_p.payload_mass_kg,
             "link_damping_nms_per_rad": truth_p.link_damping_nms_per_rad,
             "coulomb_friction_nm": truth_i.coulomb_friction_nm,
             "viscous_friction_nms_per_rad": truth_i.viscous_friction_nms_per_rad}
    runs = excite(truth_p, truth_i, (300.0, 1200.0, 3900.0), seed)
    res = identify(runs, params=NOMINAL, imperfections=IMP)
    assert res.not_identifiable == {}
    for name, value in truth.items():
        est, se = res.estimates[name], res.stderr[name]
        assert abs(est - value) < 0.03 * value, (name, est, value)
        assert abs(est - value) < 3.5 * se, (name, est, value, se)  # the error bar covers it
        assert se < 0.05 * value  # and it is not vacuous
    assert res.params.payload_mass_kg == pytest.approx(res.estimates["payload_mass_kg"])
    assert res.imperfections.coulomb_friction_nm == pytest.approx(
        res.estimates["coulomb_friction_nm"])
    for c, after in res.residual_rms.items():
        assert after <= res.initial_residual_rms[c] * 1.001
    # the fit explains the runs as well as the truth does, and no better (no over-fitting):
    # what is left is the sensors' noise and what the in-loop noise made the arm do
    at_truth = identify(runs, fit=("coulomb_friction_nm",), params=truth_p,
                        imperfections=truth_i).initial_residual_rms
    for c, after in res.residual_rms.items():
        assert 0.9 * at_truth[c] <= after <= 1.1 * at_truth[c], (c, after, at_truth[c])
    # and what is left on the tip is the strain gauges' noise
    assert abs(res.residual_rms["tip_deflection_m"] / IMP.strain_gauge_noise_m - 1) < 0.05


def test_fits_motor_inertia_from_rest_to_rest_moves_too() -> None:
    truth_p = replace(NOMINAL, motor_inertia_kg_m2=1.3 * NOMINAL.motor_inertia_kg_m2)
    runs = excite(truth_p, IMP, (600.0, 3900.0), seed=7)
    res = identify(runs, fit=("motor_inertia_kg_m2", "coulomb_friction_nm"), params=NOMINAL)
    est, se = res.estimates["motor_inertia_kg_m2"], res.stderr["motor_inertia_kg_m2"]
    assert abs(est - truth_p.motor_inertia_kg_m2) < 0.03 * truth_p.motor_inertia_kg_m2
    assert abs(est - truth_p.motor_inertia_kg_m2) < 3.5 * se


def test_reports_what_the_runs_cannot_determine() -> None:
    runs = excite(NOMINAL, IMP, (1000.0,), seed=5)
    res = identify(runs, fit=("coulomb_friction_nm", "nominal_payload_scale",
                              "pressure_lag_s"), params=NOMINAL)
    # the controller's belief is fixed by each run, and a single constant stiffness never
    # moves the regulator: neither changes any recorded channel
    assert set(res.not_identifiable) == {"nominal_payload_scale", "pressure_lag_s"}
    assert "nominal_payload_scale" not in res.estimates
    assert res.imperfections.pressure_lag_s == IMP.pressure_lag_s
    assert abs(res.estimates["coulomb_friction_nm"] - IMP.coulomb_friction_nm) < 0.03 * 0.02


def test_pressure_lag_is_identifiable_when_the_stiffness_steps() -> None:
    truth_i = replace(IMP, pressure_lag_s=0.1)
    exp = MotionExperiment(controller="PD", excitation=Excitation(
        stiffness_levels_n_per_m=(300.0, 3900.0, 300.0), multisine_s=1.5, rest_s=0.4),
        a_max_rad_s2=20.0, j_max_rad_s3=400.0, imperfections=truth_i, settle_s=0.3)
    run = measure(simulate_motion(exp, NOMINAL, controller_params=NOMINAL), seed=3)
    res = identify([run], fit=("pressure_lag_s",), params=NOMINAL)
    assert res.not_identifiable == {}
    assert abs(res.estimates["pressure_lag_s"] - 0.1) < 0.005


def test_null_space_detects_an_exact_combination() -> None:
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=500), rng.normal(size=500)
    jac = np.column_stack([a, b, 2 * a - 3 * b, np.zeros(500)])
    out = _null_space_names(jac, ["a", "b", "c", "d"])
    assert set(out) == {"a", "b", "c", "d"}
    assert "does not change" in out["d"] and "combination" in out["c"]
    assert _null_space_names(jac[:, :2], ["a", "b"]) == {}


def test_hac_standard_errors_match_monte_carlo_with_correlated_noise() -> None:
    """Oracle: the spread of 400 least-squares fits of a line to AR(1) noise (ρ = 0.9)."""
    rng = np.random.default_rng(1)
    n, rho = 2000, 0.9
    x = np.column_stack([np.ones(n), np.sin(np.linspace(0, 6, n))])
    estimates, predicted = [], []
    for _ in range(400):
        e = lfilter([np.sqrt(1 - rho**2)], [1.0, -rho], rng.normal(size=n))
        beta, *_ = np.linalg.lstsq(x, e, rcond=None)
        cov, _ = _hac_covariance(x, e - x @ beta, [(0, n)], 1)
        estimates.append(beta)
        predicted.append(np.sqrt(np.diag(cov)))
    mc = np.std(estimates, axis=0)
    hac = np.median(predicted, axis=0)
    naive = np.sqrt(np.diag(np.linalg.inv(x.T @ x)))  # what white-noise errors would claim
    assert np.all(np.abs(hac / mc - 1) < 0.3), (hac, mc)
    assert np.all(naive < 0.5 * mc)  # so the correction matters


@pytest.mark.parametrize(("kwargs", "field"), [
    ({"fit": ("no_such",)}, "fit"), ({"fit": ()}, "fit"),
    ({"fit": ("encoder_counts_per_rev",)}, "fit"), ({"fit": ("strain_gauge_noise_m",)}, "fit"),
    ({"channels": ("nope",)}, "channels")])
def test_bad_requests_name_the_field(kwargs: dict, field: str) -> None:
    run = simulate_motion(MotionExperiment(settle_s=0.1))
    with pytest.raises(InvalidParameter) as err:
        identify([run], **kwargs)
    assert err.value.name == field


def test_refuses_no_runs_and_other_objects() -> None:
    with pytest.raises(InvalidParameter, match="at least one"):
        identify([])
    with pytest.raises(InvalidParameter, match="MotionResult"):
        identify(["run"])  # type: ignore[list-item]
