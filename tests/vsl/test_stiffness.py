"""Eq. (18), its inverse, eq. (2) and the eq. (88) schedule."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from vsl.params import RigParams
from vsl.stiffness import (
    link_stiffness_from_pressure,
    pressure_from_link_stiffness,
    scheduled_link_stiffness,
    torsional_stiffness,
)


def test_end_points_of_eq_18():
    """Against the figures worked out independently in shared/paper/NOTES.md (not a retyped
    formula): K_L(0 Pa) ≈ 165.5 N/m and K_L(80 kPa) ≈ 4016 N/m, bracketing Table 1's
    measured 140–3900 N/m within the fit's error."""
    assert link_stiffness_from_pressure(0.0) == pytest.approx(165.5, abs=0.05)
    assert link_stiffness_from_pressure(8e4) == pytest.approx(4016, abs=1)
    lo, hi = link_stiffness_from_pressure(0.0), link_stiffness_from_pressure(8e4)
    assert abs(lo - 140.0) / 140.0 < 0.2 and abs(hi - 3900.0) / 3900.0 < 0.05


def test_monotonic_over_the_range():
    p = np.linspace(0, 8e4, 10001)
    assert np.all(np.diff(link_stiffness_from_pressure(p)) > 0)


@given(st.floats(min_value=0.0, max_value=8e4))
def test_inverse_round_trips(p):
    k = link_stiffness_from_pressure(p)
    assert pressure_from_link_stiffness(k) == pytest.approx(p, abs=1e-6 * 8e4)


def test_inverse_is_vectorised_and_matches_brentq():
    from scipy.optimize import brentq

    k = np.array([200.0, 1000.0, 2500.0, 3900.0])
    p = pressure_from_link_stiffness(k)
    for ki, pi in zip(k, p, strict=True):
        ref = brentq(lambda x, ki=ki: link_stiffness_from_pressure(x) - ki, 0, 8e4, xtol=1e-9)
        assert pi == pytest.approx(ref, abs=1e-5)


def _targets(rng: np.random.Generator, n: int) -> np.ndarray:
    """Targets over eq. (18)'s whole range: uniform, at both ends, on the table's nodes, and in
    runs of equal values (as a held stiffness gives)."""
    k_lo, k_hi = link_stiffness_from_pressure(0.0), link_stiffness_from_pressure(8e4)
    nodes = link_stiffness_from_pressure(np.linspace(0.0, 8e4, 257))
    k = np.concatenate([rng.uniform(k_lo, k_hi, n), [k_lo, k_hi], rng.choice(nodes, 8),
                        np.repeat(rng.uniform(k_lo, k_hi, 4), 3)])
    return rng.permutation(k)


@pytest.mark.safety
def test_inverse_matches_brentq_per_target_to_1e_9_pa():
    """Each target against its own bracketed root (scipy's brentq at machine precision)."""
    from scipy.optimize import brentq

    rng = np.random.default_rng(18)
    k = _targets(rng, 300)
    p = pressure_from_link_stiffness(k)
    for ki, pi in zip(k, p, strict=True):
        ref = brentq(lambda x, ki=ki: float(link_stiffness_from_pressure(x)) - ki, 0.0, 8e4,
                     xtol=1e-12, rtol=4 * np.finfo(float).eps)
        assert abs(pi - ref) <= 1e-9, (ki, pi, ref)


@pytest.mark.safety
def test_inverse_is_the_old_vectorised_iteration_to_the_last_bit():
    """The compiled iteration against the numpy one it replaced (tests/vsl/eq18_reference.py):
    equal bit for bit on random arrays of every size, with repeats and the range's ends, and on
    the schedules of motion runs; a closed loop with an encoder and friction would turn a
    last-bit change of the pressure into a visible change of its peak speed."""
    from tests.vsl.eq18_reference import old_pressure_from_link_stiffness
    from vsl.experiment import MotionExperiment, pressure_schedule
    from vsl.planning import plan_rest_to_rest

    rng = np.random.default_rng(20)
    for n in (0, 1, 2, 5, 100, 3000):
        k = _targets(rng, n)
        np.testing.assert_array_equal(pressure_from_link_stiffness(k),
                                      old_pressure_from_link_stiffness(k))
    for k in (link_stiffness_from_pressure(0.0), 1000.0, 3900.0):
        assert pressure_from_link_stiffness(k) == old_pressure_from_link_stiffness(k)
    params = RigParams()
    k_lo = link_stiffness_from_pressure(0.0)
    k_hi = link_stiffness_from_pressure(params.pressure_max_pa)
    for v in (0.05, 0.3, 1.04):
        exp = MotionExperiment(v_max_rad_s=v)
        traj = plan_rest_to_rest(exp.target_angle_rad, v, 1.0, 1.0)
        vel = traj.sample(np.arange(math.ceil((traj.duration_s + 1) * 2000) + 1) / 2000)[1]
        k_target = np.clip(scheduled_link_stiffness(vel, v, 140.0, 3900.0), k_lo, k_hi)
        np.testing.assert_array_equal(
            pressure_schedule(vel, exp, params),
            old_pressure_from_link_stiffness(k_target, params.pressure_max_pa))


@pytest.mark.parametrize("k", [140.0, 100.0, 5000.0])
def test_inverse_rejects_targets_outside_the_model(k):
    with pytest.raises(ValueError, match=r"k_link_n_per_m must be within eq. \(18\)'s range"):
        pressure_from_link_stiffness(k)


def test_negative_or_nan_pressure_rejected():
    with pytest.raises(ValueError, match="pressure_pa must be ≥ 0"):
        link_stiffness_from_pressure(-1.0)
    with pytest.raises(ValueError, match="pressure_pa must be finite"):
        link_stiffness_from_pressure([0.0, math.nan])


def test_torsional_stiffness_is_eq_2_and_energy_consistent():
    p = RigParams()
    k_l = 1000.0
    k = torsional_stiffness(k_l, p)
    gl = p.prb_gamma * p.flexible_length_m
    # eq. (1): four springs store the energy of the lateral spring at tip deflection γL q2
    q2 = 1e-4
    assert 4 * 0.5 * k * q2**2 == pytest.approx(0.5 * k_l * (gl * math.sin(q2)) ** 2, rel=1e-6)
    with pytest.raises(ValueError, match="k_link_n_per_m must be > 0"):
        torsional_stiffness(-1.0, p)


def test_schedule_eq_88():
    v = np.array([0.0, 0.5, 1.0, -1.0, 2.0])
    k = scheduled_link_stiffness(v, 1.0, 140.0, 3900.0)
    np.testing.assert_allclose(k, [3900.0, 2020.0, 140.0, 140.0, 140.0])
    with pytest.raises(ValueError, match="v_limit_rad_s must be > 0"):
        scheduled_link_stiffness(0.1, 0.0, 140.0, 3900.0)
    with pytest.raises(ValueError, match="k_max must be ≥ k_min"):
        scheduled_link_stiffness(0.1, 1.0, 3900.0, 140.0)
    with pytest.raises(ValueError, match="speed_rad_s must be finite"):
        scheduled_link_stiffness(math.nan, 1.0, 140.0, 3900.0)
