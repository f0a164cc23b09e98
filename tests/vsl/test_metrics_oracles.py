"""Every reported metric against an independent computation from the recorded series or from
the model's own equations, tight enough that a 1 % error fails (issue 22: a ψ reported 1 %
high passed every test of the core).

Oracles: ψ (eq. 89) as the time integral of δ_t² with δ_t rebuilt from q2 by the PRBM geometry
(δ_t = γL tan q2); peak speed from the derivative of the recorded angle; tracking error against
the planner's own reference; HIC by brute force over every window; peak force by the
Hunt–Crossley law from the recorded penetration; contact phases by a plain loop.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import trapezoid

from tests.vsl.test_safety import brute_force_hic
from vsl.contact import CONTACTS
from vsl.impact import ImpactExperiment, simulate_impact
from vsl.params import RigParams
from vsl.planning import plan_rest_to_rest
from vsl.safety import G_PAPER
from vsl.sim import MotionExperiment, simulate_motion

P = RigParams()


@pytest.fixture(scope="module", params=["PD", "PDESODF"])
def motion(request: pytest.FixtureRequest):
    return simulate_motion(MotionExperiment(controller=request.param, target_angle_rad=1.0,
                                            settle_s=0.3))


def test_psi_is_the_rms_of_the_tip_deflection_rebuilt_from_q2(motion) -> None:
    t = motion.t
    q2 = np.asarray(motion.q2_rad, dtype=np.float64)
    tip = P.prb_gamma * P.flexible_length_m * np.tan(q2)
    psi_mm = math.sqrt(trapezoid(tip**2, t) / (t[-1] - t[0])) * 1e3
    assert motion.metrics.tip_deflection_rms_mm == pytest.approx(psi_mm, rel=2e-3)
    assert motion.metrics.tip_deflection_max_mm == pytest.approx(
        float(np.max(np.abs(tip))) * 1e3, rel=1e-3)


def test_peak_speed_is_the_derivative_of_the_recorded_angle(motion) -> None:
    q1 = np.asarray(motion.q1_rad, dtype=np.float64)
    speed = np.gradient(q1, 1.0 / motion.sample_rate_hz)
    assert motion.metrics.peak_speed_rad_s == pytest.approx(float(np.max(np.abs(speed))),
                                                            rel=2e-3)


def test_tracking_error_is_against_the_planners_reference(motion) -> None:
    exp = motion.experiment
    traj = plan_rest_to_rest(exp.target_angle_rad, exp.v_max_rad_s, exp.a_max_rad_s2,
                             exp.j_max_rad_s3)
    q_d = traj.sample(np.minimum(motion.t, traj.duration_s))[0]
    err = np.asarray(motion.q1_rad, dtype=np.float64) - q_d
    assert motion.metrics.tracking_error_rms_rad == pytest.approx(
        math.sqrt(float(np.mean(err**2))), rel=1e-2, abs=1e-7)
    assert motion.metrics.tracking_error_max_rad == pytest.approx(
        float(np.max(np.abs(err))), rel=1e-2, abs=1e-7)
    assert motion.metrics.planned_duration_s == pytest.approx(traj.duration_s, rel=1e-12)


@pytest.fixture(scope="module", params=[("CSL", "rigid"), ("VSL", "foam")])
def impact(request: pytest.FixtureRequest):
    link_mode, covering = request.param
    return simulate_impact(ImpactExperiment(link_mode=link_mode, covering=covering,
                                            record_s=0.1))


def test_hic_is_the_brute_force_maximum_over_every_window(impact) -> None:
    accel_g = np.abs(np.asarray(impact.head_accel_m_s2, dtype=np.float64)) / G_PAPER
    best, _, _ = brute_force_hic(accel_g, impact.sample_rate_hz, 0.015)
    assert impact.metrics.hic15 == pytest.approx(best, rel=1e-6)
    assert impact.metrics.peak_head_accel_g == pytest.approx(float(accel_g.max()), rel=1e-6)


def test_peak_force_follows_the_contact_law_from_the_recorded_penetration(impact) -> None:
    law = CONTACTS[impact.experiment.covering]
    pen = np.asarray(impact.penetration_m, dtype=np.float64)
    rate = np.gradient(pen, 1.0 / impact.sample_rate_hz)
    lam = law.damping_factor(impact.experiment.impact_speed_m_s)
    force = np.where(pen > 0, law.stiffness * np.maximum(pen, 0) ** law.exponent
                     * (1 + lam * rate), 0.0)
    assert impact.metrics.peak_force_n == pytest.approx(float(np.max(force)), rel=5e-3)


def test_contact_phases_by_a_plain_loop(impact) -> None:
    """Runs of force > 0.05 N, gaps of up to 0.2 ms (4 samples) merged, in times after the
    first sample with any force."""
    force = np.asarray(impact.contact_force_n, dtype=np.float64)
    fs = impact.sample_rate_hz
    phases: list[list[int]] = []
    for i, f in enumerate(force):
        if f > 0.05:
            if phases and i - phases[-1][1] <= 5:
                phases[-1][1] = i
            else:
                phases.append([i, i])
    first = int(np.argmax(force > 0))
    expected = [((a - first) / fs, (b - first) / fs) for a, b in phases]
    assert len(impact.metrics.phases_s) == len(expected)
    np.testing.assert_allclose(np.array(impact.metrics.phases_s), np.array(expected),
                               atol=0.5 / fs)
    assert impact.metrics.impact_speed_m_s == pytest.approx(
        impact.experiment.impact_speed_m_s, rel=0.03)
