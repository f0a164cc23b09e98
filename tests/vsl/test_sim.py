"""The closed-loop motion simulator: convergence, reproducibility, the paper's findings, limits."""

import math
from dataclasses import replace

import numpy as np
import pytest

from vsl.params import RigParams
from vsl.sim import (
    CHANNELS,
    Imperfections,
    MotionExperiment,
    simulate_many,
    simulate_motion,
    simulate_motion_samples,
)
from vsl.stiffness import link_stiffness_from_pressure


@pytest.mark.parametrize("controller", ["PD", "PDESO", "PDESODF"])
def test_plant_integration_converges_at_fourth_order(controller):
    # no sensor noise or quantisation, so that runs differ only by the plant's step
    imp = replace(Imperfections(), strain_gauge_noise_m=0.0, encoder_counts_per_rev=0)
    runs = [simulate_motion_samples(MotionExperiment(controller=controller, imperfections=imp,
                                                     plant_substeps=n), RigParams())[1]
            for n in (1, 2, 4, 32)]
    d_q = [np.max(np.abs(r[:, 0] - runs[-1][:, 0])) for r in runs[:-1]]
    d_tip = [np.max(np.abs(r[:, 5] - runs[-1][:, 5])) for r in runs[:-1]]
    assert d_q[0] / d_q[1] > 10 and d_q[1] / d_q[2] > 10  # RK4: 16 per halving
    assert d_q[0] < 1e-8  # the default, one RK4 step per control cycle
    assert d_tip[0] < 1e-8  # 10 nm, against a deflection of tens of µm


def test_the_seed_makes_runs_reproducible():
    a = simulate_motion(MotionExperiment(seed=3))
    b = simulate_motion(MotionExperiment(seed=3))
    c = simulate_motion(MotionExperiment(seed=4))
    np.testing.assert_array_equal(a.data, b.data)
    assert not np.array_equal(a.data, c.data)


def test_result_layout_and_memory_of_a_ten_second_run():
    r = simulate_motion(MotionExperiment(settle_s=10.0 - (math.pi + 2)))
    assert r.t[-1] == pytest.approx(10.0, abs=1e-3)
    assert r.data.shape == (r.t.size, len(CHANNELS))
    assert r.nbytes <= 2 * 1024 * 1024
    for name in CHANNELS:
        assert getattr(r, name).shape == r.t.shape
    with pytest.raises(AttributeError):
        _ = r.no_such_channel


def test_the_papers_motion_test_pd_fails_and_eso_tracks():
    pd = simulate_motion(MotionExperiment(controller="PD")).metrics
    eso = simulate_motion(MotionExperiment(controller="PDESO")).metrics
    # Coulomb friction against the FL-PD's stiffness M̄·K_P leaves a large error
    assert pd.tracking_error_max_rad > 0.1
    assert pd.final_error_rad > 0.05
    assert eso.tracking_error_max_rad < 0.005
    assert eso.final_error_rad < 0.001
    assert eso.peak_speed_rad_s < 1.02  # VC = 1 rad/s, respected to the tracking error
    assert eso.peak_torque_nm < 0.5


def test_stiffness_follows_the_schedule_through_the_regulator():
    r = simulate_motion(MotionExperiment(controller="PDESO"))
    k = np.asarray(r.k_link_n_per_m, float)
    v_ref = np.asarray(r.q1_dot_ref_rad_s, float)
    assert k[0] == pytest.approx(3900.0, rel=1e-6)  # K_max at rest
    cruise = np.abs(v_ref - 1.0) < 1e-9
    # eq. (18) cannot go below K_L(0 Pa) ≈ 165.5 N/m, so Table 1's 140 N/m is clipped to it
    k_floor = link_stiffness_from_pressure(0.0)
    assert np.min(k[cruise]) == pytest.approx(k_floor, rel=1e-3)
    assert np.all(np.asarray(r.pressure_pa) >= 0)


def test_constant_stiffness_mode_holds_the_pressure():
    r = simulate_motion(MotionExperiment(controller="PDESO", stiffness_mode="constant",
                                         k_constant_n_per_m=2000.0))
    np.testing.assert_allclose(r.k_link_n_per_m, 2000.0, rtol=1e-5)


def test_simulate_many_matches_serial_runs_in_order():
    exps = [MotionExperiment(controller=c, seed=s) for c in ("PD", "PDESO") for s in (0, 1)]
    parallel = simulate_many(exps, workers=2)
    serial = simulate_many(exps, workers=1)
    for p, s, e in zip(parallel, serial, exps, strict=True):
        assert p.experiment == e
        np.testing.assert_array_equal(p.data, s.data)
    with pytest.raises(ValueError, match=r"experiments\[0\] must be a MotionExperiment"):
        simulate_many([{"controller": "PD"}])  # type: ignore[list-item]
    with pytest.raises(ValueError, match="workers must be an integer ≥ 1"):
        simulate_many(exps, workers=0)


@pytest.mark.parametrize(
    ("kwargs", "needle"),
    [
        ({"controller": "PID"}, "controller must be one of"),
        ({"v_max_rad_s": -1.0}, "v_max_rad_s must be > 0"),
        ({"a_max_rad_s2": math.nan}, "a_max_rad_s2 must be finite"),
        ({"target_angle_rad": math.inf}, "target_angle_rad must be finite"),
        ({"k_min_n_per_m": 4000.0}, "k_max_n_per_m must be ≥ k_min_n_per_m"),
        ({"stiffness_mode": "soft"}, "stiffness_mode must be"),
        ({"control_rate_hz": 0.0}, "control_rate_hz must be in"),
        ({"plant_substeps": 0}, "plant_substeps must be an integer"),
        ({"seed": -1}, "seed must be an integer ≥ 0"),
        ({"settle_s": -1.0}, "settle_s must be in"),
    ],
)
def test_experiment_validation_names_the_field(kwargs, needle):
    with pytest.raises(ValueError, match=needle):
        MotionExperiment(**kwargs)


@pytest.mark.parametrize(
    ("kwargs", "needle"),
    [
        ({"coulomb_friction_nm": -0.1}, "coulomb_friction_nm must be ≥ 0"),
        ({"nominal_payload_scale": 0.0}, "nominal_payload_scale must be > 0"),
        ({"encoder_counts_per_rev": 1.5}, "encoder_counts_per_rev must be an integer"),
        ({"disturbance_torque_nm": math.nan}, "disturbance_torque_nm must be finite"),
    ],
)
def test_imperfections_validate(kwargs, needle):
    with pytest.raises(ValueError, match=needle):
        Imperfections(**kwargs)
