"""Linear stability of the sampled closed loop, and agreement with the nonlinear simulation."""

import math
from dataclasses import replace

import numpy as np
import pytest
import scipy.linalg

from vsl.control import ControllerGains, eso_matrices
from vsl.params import RigParams
from vsl.sim import Imperfections, MotionExperiment, simulate_motion
from vsl.stability import closed_loop_spectral_radius

K_RANGE = (165.5, 1000.0, 2000.0, 3000.0, 3900.0)
PAPER_LAW = ControllerGains(slow_manifold="paper")


@pytest.mark.parametrize("kind", ["PD", "PDESO", "PDESODF"])
def test_controllers_are_stable_over_the_stiffness_range_at_2_khz(kind):
    assert max(closed_loop_spectral_radius(kind, k) for k in K_RANGE) < 1


def test_deflection_feedback_as_printed_is_unstable_when_stiff_at_2_khz():
    assert closed_loop_spectral_radius("PDESODF", 3900.0, gains=PAPER_LAW) > 1
    assert closed_loop_spectral_radius("PDESODF", 1000.0, gains=PAPER_LAW) < 1
    assert closed_loop_spectral_radius("PDESODF", 3900.0, 10_000.0, gains=PAPER_LAW) < 1


@pytest.mark.parametrize(("gains", "unstable"), [(PAPER_LAW, True), (ControllerGains(), False)])
def test_the_nonlinear_simulation_agrees_with_the_linear_analysis(gains, unstable):
    # hold still at the stiffest link with a tiny initial offset: growth iff radius > 1
    imp = replace(Imperfections.none(), disturbance_torque_nm=1e-6)
    exp = MotionExperiment(controller="PDESODF", target_angle_rad=0.0, settle_s=4.0,
                           stiffness_mode="constant", k_constant_n_per_m=3900.0,
                           imperfections=imp, gains=gains)
    q2 = np.abs(np.asarray(simulate_motion(exp).q2_rad, float))
    n = q2.size // 4
    late, early = q2[-n:].max(), q2[n:2 * n].max()
    assert (late > 10 * early) == unstable


def test_validates_stiffness():
    with pytest.raises(ValueError, match="k_link_n_per_m must be > 0"):
        closed_loop_spectral_radius("PD", 0.0)


def _hand_linearised_radius(kind: str, k_link: float, rate_hz: float = 2000.0,
                            gains: ControllerGains | None = None) -> float:
    """The sampled closed loop at rest, linearised by hand (not by differencing the
    simulator): the plant's exact zero-order-hold discretisation (scipy's matrix exponential)
    and the controllers of §3 written out in their linear terms at q = q̇ = 0."""
    g = gains or ControllerGains()
    p = RigParams()
    gam, length = p.prb_gamma, p.flexible_length_m
    a_ = p.hub_radius_m + (1 - gam) * length / 2
    b_, c_, d_ = gam * length / 2, p.payload_radius_m + (1 - gam) * length, gam * length
    ml, mp = p.link_mass_kg, p.payload_mass_kg
    alpha = (2 * ml * (a_**2 + b_**2) + mp * (c_**2 + d_**2) + p.motor_inertia_kg_m2
             + p.payload_inertia_kg_m2 + 2 * p.link_inertia)
    beta, delta = 2 * ml * a_ * b_ + mp * c_ * d_, 2 * ml * b_**2 + mp * d_**2 + 2 * p.link_inertia
    m11, m12, m22 = alpha + 2 * beta, delta + beta, delta  # eq. (8) at q2 = 0
    four_k = 4 * k_link * (gam * length) ** 2 / 4  # eq. (2)
    damp = p.link_damping_nms_per_rad
    minv = np.linalg.inv(np.array([[m11, m12], [m12, m22]]))
    a_c = np.zeros((4, 4))
    a_c[:2, 2:] = np.eye(2)
    a_c[2:, :] = minv @ np.array([[0, 0, 0, 0], [0, -four_k, 0, -damp]])
    b_c = np.concatenate([np.zeros(2), minv[:, 0]])
    dt = 1.0 / rate_hz
    big = np.zeros((5, 5))
    big[:4, :4], big[:4, 4] = a_c, b_c
    e = scipy.linalg.expm(big * dt)
    ad, bd = e[:4, :4], e[:4, 4]
    phi, gmat = eso_matrices(g.eso_gains, dt, g.eso_discretization)
    f = 1 - math.exp(-2 * math.pi * g.derivative_cutoff_hz * dt)
    m_bar = m11 - m12**2 / m22
    # z = [q1, q2, w1, w2, x1, x2, x3, q1_prev, q1_rate, q2_prev, q2_rate]
    n = 11

    def step(z: np.ndarray) -> np.ndarray:
        q1, q2, x, q1p, r1, q2p, r2 = z[0], z[1], z[4:7], z[7], z[8], z[9], z[10]
        r1 = r1 + f * ((q1 - q1p) / dt - r1)
        r2 = r2 + f * ((q2 - q2p) / dt - r2)
        q1d = r1 if kind == "PD" else x[1]
        v = -g.kp * q1 - g.kd * q1d - (x[2] if kind != "PD" else 0.0)
        if kind == "PDESODF":
            eps = m22 / four_k
            slow = v + (x[2] if g.slow_manifold == "with_disturbance" else 0.0)
            y1 = q2 / eps + m12 * slow / m22
            v = v + m22 / m12 * (g.alpha1 * y1 + g.alpha2 * r2)
        tau = m_bar * v - m12 * (four_k * q2 + damp * r2) / m22
        x_next = phi @ x + gmat @ np.array([v, q1]) if kind != "PD" else x
        plant = ad @ z[:4] + bd * tau
        return np.concatenate([plant, x_next, [q1, r1, q2, r2]])

    jac = np.column_stack([step(col) for col in np.eye(n)])
    if kind == "PD":
        keep = [i for i in range(n) if i not in (4, 5, 6)]
        jac = jac[np.ix_(keep, keep)]
    return float(np.max(np.abs(np.linalg.eigvals(jac))))


@pytest.mark.parametrize("kind", ["PD", "PDESO", "PDESODF"])
@pytest.mark.parametrize("k_link", [165.5, 1000.0, 3900.0])
def test_spectral_radius_equals_a_hand_linearisation(kind, k_link):
    ours = closed_loop_spectral_radius(kind, k_link)
    assert ours == pytest.approx(_hand_linearised_radius(kind, k_link), abs=1e-6)


def test_hand_linearisation_also_finds_the_printed_law_unstable():
    assert _hand_linearised_radius("PDESODF", 3900.0, gains=PAPER_LAW) > 1
    assert closed_loop_spectral_radius("PDESODF", 3900.0, gains=PAPER_LAW) == pytest.approx(
        _hand_linearised_radius("PDESODF", 3900.0, gains=PAPER_LAW), abs=1e-6)
