"""The excitation reference: closed-form derivatives, the rig's limits, and its use in a run."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vsl import InvalidParameter, MotionStepper, SpeedSupervisor
from vsl.excitation import Excitation, excitation_profile, multisine
from vsl.sim import MotionExperiment, simulate_motion

RATE = 2000.0


def test_multisine_derivatives_match_finite_differences() -> None:
    f = np.array([0.5, 1.3, 4.0, 7.5])
    a = 1.0 / f
    t = np.linspace(0.0, 3.0, 300_001)
    q0, q1, q2, q3 = multisine(t, 3.0, f, a)
    h = t[1] - t[0]
    for lower, upper in ((q0, q1), (q1, q2), (q2, q3)):
        numeric = np.gradient(lower, h)
        assert np.max(np.abs(numeric[5:-5] - upper[5:-5])) < 1e-4 * np.max(np.abs(upper))


def test_multisine_vanishes_to_the_jerk_at_both_ends() -> None:
    f, a = np.array([0.7, 3.0]), np.array([1.0, 0.3])
    ends = multisine(np.array([0.0, 2.0]), 2.0, f, a)
    for q in ends[:3]:
        assert np.allclose(q, 0.0, atol=1e-12)
    assert np.allclose(ends[3], 0.0, atol=1e-9)


@pytest.mark.parametrize(("v", "a", "j"), [(1.0, 20.0, 400.0), (0.5, 1.0, 1.0),
                                          (2.0, 50.0, 50.0)])
def test_profile_stays_within_vc_ac_jc(v: float, a: float, j: float) -> None:
    exc = Excitation(stiffness_levels_n_per_m=(300.0, 3900.0), multisine_s=2.0,
                     moves_rad=(0.8, -0.8), rest_s=0.2)
    prof = excitation_profile(exc, v, a, j, 20_000.0)
    dt = 1.0 / 20_000.0
    assert np.max(np.abs(prof.velocity_rad_s)) <= v * (1 + 1e-9)
    assert np.max(np.abs(prof.acceleration_rad_s2)) <= a * (1 + 1e-9)
    jerk = np.diff(prof.acceleration_rad_s2) / dt  # numerical: no hidden jumps anywhere
    assert np.max(np.abs(jerk)) <= j * 1.01
    # position and velocity are consistent along the whole reference
    vel_num = np.gradient(prof.position_rad, dt)
    assert np.max(np.abs(vel_num - prof.velocity_rad_s)) < 1e-3 * v
    assert np.max(np.abs(prof.position_rad)) <= 0.8 + exc.amplitude_max_rad + 1e-9
    assert set(np.unique(prof.stiffness_n_per_m)) == {300.0, 3900.0}


def test_excitation_run_holds_its_stiffness_levels_and_ends_at_rest() -> None:
    exc = Excitation(stiffness_levels_n_per_m=(400.0, 2000.0), multisine_s=1.5,
                     moves_rad=(0.5,), rest_s=0.3)
    exp = MotionExperiment(controller="PDESO", excitation=exc, a_max_rad_s2=10.0,
                           j_max_rad_s3=100.0, settle_s=0.5)
    res = simulate_motion(exp)
    k = res.k_link_n_per_m
    first = res.t < 0.3 + 1.5
    assert np.allclose(k[first][len(k[first]) // 2:], 400.0, rtol=1e-6)
    assert abs(float(k[-1]) - 2000.0) < 1.0
    assert abs(float(res.q1_ref_rad[-1]) - 0.5 - 0.5) < 1e-12  # two levels × +0.5 rad
    assert res.metrics.peak_speed_rad_s < 1.05 * exp.v_max_rad_s


def test_supervisor_stops_an_excitation_like_any_motion() -> None:
    exc = Excitation(stiffness_levels_n_per_m=(3900.0,), multisine_s=2.0, moves_rad=(1.0,))
    exp = MotionExperiment(controller="PD", excitation=exc, v_max_rad_s=1.0,
                           a_max_rad_s2=20.0, j_max_rad_s3=400.0)
    st = MotionStepper(exp, supervisor=SpeedSupervisor(trip_rad_s=0.3))
    data = st.run_to_end()
    assert st.trip is not None  # the move after the multisine passes 0.3 rad/s
    assert data.shape[0] < st.planned_samples
    assert np.max(np.abs(data[:, 2])) < 1.3 * 0.3
    assert abs(float(data[-1, 2])) < 0.05  # hub at rest at the end


@pytest.mark.parametrize(("field", "value"), [
    ("stiffness_levels_n_per_m", ()), ("stiffness_levels_n_per_m", (0.0,)),
    ("tones", 0), ("f_max_hz", 0.1), ("amplitude_max_rad", 0.0), ("moves_rad", (math.nan,)),
    ("multisine_s", -1.0)])
def test_bad_excitation_names_the_field(field: str, value: object) -> None:
    with pytest.raises(InvalidParameter) as err:
        Excitation(**{field: value})  # type: ignore[arg-type]
    assert err.value.name == field


def test_the_cheap_duration_equals_the_sampled_profiles() -> None:
    """Oracle: the profile itself, over seeded random excitations and limits."""
    from vsl.excitation import excitation_duration_s

    rng = np.random.default_rng(3)
    for _ in range(25):
        exc = Excitation(
            stiffness_levels_n_per_m=tuple(rng.uniform(200, 3900, rng.integers(1, 4))),
            multisine_s=float(rng.choice([0.0, rng.uniform(0.1, 2.0)])),
            moves_rad=tuple(rng.uniform(-2, 2, rng.integers(0, 3))),
            rest_s=float(rng.uniform(0, 0.5)))
        v, a, j = rng.uniform(0.2, 2), rng.uniform(1, 40), rng.uniform(5, 400)
        settle = float(rng.uniform(0, 1))
        want = excitation_profile(exc, v, a, j, RATE, settle).duration_s
        assert excitation_duration_s(exc, v, a, j, RATE, settle) == pytest.approx(want, abs=1e-12)
