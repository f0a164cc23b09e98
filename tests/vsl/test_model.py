"""The PRBM model against an independent symbolic Lagrangian, its structure and its energy."""

import functools
import math
from dataclasses import replace

import numpy as np
import pytest
import sympy as sp

from vsl import _sim_kernel as sk
from vsl.model import (
    coriolis_matrix,
    forward_dynamics,
    mass_matrix,
    model_coefficients,
    spring_torque,
    tip_deflection,
    torsion_from_tip_deflection,
    total_energy,
)
from vsl.params import RigParams

P = RigParams()
RNG = np.random.default_rng(20261212)


@functools.cache
def _symbolic_accelerations():
    """q̈(q, q̇, τ, K_L) from positions → velocities → Lagrangian → Euler–Lagrange, in sympy."""
    t = sp.symbols("t")
    q1, q2 = sp.Function("q1")(t), sp.Function("q2")(t)
    tau, k_l = sp.symbols("tau k_l")
    g, length = P.prb_gamma, P.flexible_length_m
    rb, rp = P.hub_radius_m, P.payload_radius_m

    def point(r_root, r_seg):
        return sp.Matrix([r_root * sp.cos(q1) + r_seg * sp.cos(q1 + q2),
                          r_root * sp.sin(q1) + r_seg * sp.sin(q1 + q2)])

    mid = point(rb + (1 - g) * length / 2, g * length / 2)  # centroid of a PRB middle segment
    tip = point(rp + (1 - g) * length, g * length)  # the payload
    v_mid, v_tip = mid.diff(t), tip.diff(t)
    kinetic = (2 * sp.Rational(1, 2) * P.link_mass_kg * v_mid.dot(v_mid)
               + sp.Rational(1, 2) * P.payload_mass_kg * v_tip.dot(v_tip)
               + sp.Rational(1, 2) * (P.motor_inertia_kg_m2 + P.payload_inertia_kg_m2)
               * q1.diff(t) ** 2
               + 2 * sp.Rational(1, 2) * P.link_inertia * (q1.diff(t) + q2.diff(t)) ** 2)
    k_spring = k_l * (g * length) ** 2 / 4
    potential = 4 * sp.Rational(1, 2) * k_spring * q2**2
    lag = kinetic - potential
    forces = [tau, -P.link_damping_nms_per_rad * q2.diff(t)]
    eqs = [sp.diff(lag.diff(qi.diff(t)), t) - lag.diff(qi) - f
           for qi, f in zip((q1, q2), forces, strict=True)]
    s = sp.symbols("x1 x2 w1 w2 a1 a2")
    subs = {q1.diff(t, 2): s[4], q2.diff(t, 2): s[5], q1.diff(t): s[2], q2.diff(t): s[3],
            q1: s[0], q2: s[1]}
    eqs = [e.subs(subs) for e in eqs]
    # the equations are linear in q̈: A(q, q̇, τ, K_L) q̈ = b; solved numerically per state
    # (sympy's symbolic solve of the 2×2 took 10–90 s for the same oracle)
    a_mat, b_vec = sp.linear_eq_to_matrix(eqs, [s[4], s[5]])
    args = (s[0], s[1], s[2], s[3], tau, k_l)
    f_a, f_b = sp.lambdify(args, a_mat, "numpy"), sp.lambdify(args, b_vec, "numpy")

    def accelerations(*state):
        states = np.column_stack(np.broadcast_arrays(*(np.asarray(x, float) for x in state)))
        acc = np.array([np.linalg.solve(np.array(f_a(*x), dtype=float),
                                        np.array(f_b(*x), dtype=float).ravel()) for x in states])
        return acc[:, 0], acc[:, 1]

    return accelerations


def _random_states(n):
    q = np.column_stack([RNG.uniform(-np.pi, np.pi, n), RNG.uniform(-0.3, 0.3, n)])
    qd = RNG.normal(0, 2, (n, 2))
    tau = RNG.normal(0, 0.5, n)
    k_l = RNG.uniform(140, 3900, n)
    return q, qd, tau, k_l


def test_forward_dynamics_matches_symbolic_lagrangian():
    f = _symbolic_accelerations()
    q, qd, tau, k_l = _random_states(200)
    ours = forward_dynamics(P, q, qd, tau, k_l)
    ref = np.column_stack(f(q[:, 0], q[:, 1], qd[:, 0], qd[:, 1], tau, k_l))
    np.testing.assert_allclose(ours, ref, rtol=1e-9, atol=1e-9)


@functools.cache
def _symbolic_m_and_c():
    """M(q) as the Hessian of the kinetic energy in q̇, and C(q, q̇) from its Christoffel
    symbols c_ijk = ½(∂m_kj/∂q_i + ∂m_ki/∂q_j − ∂m_ij/∂q_k), all in sympy from the positions."""
    x1, x2, w1, w2 = sp.symbols("x1 x2 w1 w2")
    g, length = P.prb_gamma, P.flexible_length_m
    rb, rp = P.hub_radius_m, P.payload_radius_m

    def velocity(r_root, r_seg):
        pos = sp.Matrix([r_root * sp.cos(x1) + r_seg * sp.cos(x1 + x2),
                         r_root * sp.sin(x1) + r_seg * sp.sin(x1 + x2)])
        return pos.jacobian([x1, x2]) * sp.Matrix([w1, w2])

    v_mid = velocity(rb + (1 - g) * length / 2, g * length / 2)
    v_tip = velocity(rp + (1 - g) * length, g * length)
    kinetic = (P.link_mass_kg * v_mid.dot(v_mid) + P.payload_mass_kg * v_tip.dot(v_tip) / 2
               + (P.motor_inertia_kg_m2 + P.payload_inertia_kg_m2) * w1**2 / 2
               + P.link_inertia * (w1 + w2) ** 2)
    m = sp.hessian(kinetic, [w1, w2])
    q, w = [x1, x2], [w1, w2]
    c = sp.Matrix(2, 2, lambda k, j: sum(
        sp.Rational(1, 2) * (m[k, j].diff(q[i]) + m[k, i].diff(q[j]) - m[i, j].diff(q[k]))
        * w[i] for i in range(2)))
    return (sp.lambdify((x1, x2), m, "numpy"), sp.lambdify((x1, x2, w1, w2), c, "numpy"))


def test_mass_matrix_is_the_symbolic_one_and_positive_definite():
    f_m, _ = _symbolic_m_and_c()
    q, _, _, _ = _random_states(300)
    m = mass_matrix(P, q)
    ref = np.array([np.array(f_m(a, b), dtype=float) for a, b in q])
    np.testing.assert_allclose(m, ref, rtol=1e-12, atol=1e-15)
    assert np.all(np.linalg.eigvalsh(m) > 0)


def test_coriolis_matrix_is_the_symbolic_christoffel_one():
    """Also checks eq. (16)'s C22 = 0 against the symbols, not against our own code."""
    _, f_c = _symbolic_m_and_c()
    q, qd, _, _ = _random_states(300)
    c = coriolis_matrix(P, q, qd)
    ref = np.array([np.array(f_c(a, b, u, v), dtype=float)
                    for (a, b), (u, v) in zip(q, qd, strict=True)])
    np.testing.assert_allclose(c, ref, rtol=1e-10, atol=1e-14)
    np.testing.assert_allclose(ref[:, 1, 1], 0.0, atol=1e-15)


def test_mdot_minus_2c_is_skew_symmetric():
    q, qd, _, _ = _random_states(200)
    h = 1e-6
    m_dot = (mass_matrix(P, q + h * qd) - mass_matrix(P, q - h * qd)) / (2 * h)
    n = m_dot - 2 * coriolis_matrix(P, q, qd)
    np.testing.assert_allclose(n + np.swapaxes(n, -1, -2), 0.0, atol=1e-8)


def test_spring_torque_is_eq_14():
    q, _, _, k_l = _random_states(50)
    phi = spring_torque(P, q, k_l)
    gl = P.prb_gamma * P.flexible_length_m
    np.testing.assert_allclose(phi[:, 1], k_l * gl**2 * q[:, 1])
    assert np.all(phi[:, 0] == 0)


def test_single_state_shapes():
    assert mass_matrix(P, [0.0, 0.1]).shape == (2, 2)
    assert forward_dynamics(P, [0.0, 0.1], [0.0, 0.0], 0.1, 500.0).shape == (2,)


def _free_run(params, x0, k_link, h, n, tau=0.0):
    state = sk.new_plant_state(0.0)  # the pressure is unused here: K_L is given
    for name, value in zip(("q1", "q2", "qd1", "qd2"), x0, strict=True):
        state[0][name] = value
    out = np.empty(n + 1, dtype=sk.PLANT_STATE)
    sk.integrate_free(model_coefficients(params), state, tau, k_link, h, n, out)
    return np.stack([out[name] for name in ("q1", "q2", "qd1", "qd2")], axis=1)


def test_energy_is_conserved_without_torque_friction_or_damping():
    params = replace(P, link_damping_nms_per_rad=0.0)
    drift = []
    for h in (2.5e-4, 1.25e-4):  # 2 s on the softest link, at the simulator's step and half
        out = _free_run(params, [0.0, 0.05, 1.0, -2.0], 140.0, h, round(2.0 / h))
        e = total_energy(params, out[:, :2], out[:, 2:], 140.0)
        drift.append(np.max(np.abs(e - e[0])) / e[0])
    assert drift[0] < 1e-8
    assert drift[0] / drift[1] > 12  # RK4: energy error O(h⁴), ideally 16


def test_energy_balance_with_constant_torque():
    # dE/dt = τ q̇1 without damping: E(t) − E(0) = τ (q1(t) − q1(0))
    params = replace(P, link_damping_nms_per_rad=0.0)
    out = _free_run(params, [0.0, 0.0, 0.0, 0.0], 3900.0, 1e-4, 10000, tau=0.05)
    e = total_energy(params, out[:, :2], out[:, 2:], 3900.0)
    np.testing.assert_allclose(e - e[0], 0.05 * (out[:, 0] - out[0, 0]), atol=1e-10)


def test_damping_dissipates():
    out = _free_run(P, [0.0, 0.05, 0.0, 0.0], 1000.0, 2.5e-4, 8000)
    e = total_energy(P, out[:, :2], out[:, 2:], 1000.0)
    assert np.all(np.diff(e) <= 1e-15)
    assert e[-1] < 0.9 * e[0]


def test_softest_link_oscillates_at_the_papers_6_65_hz():
    # the paper's estimate removes the link's mass and holds the hub: a huge hub inertia
    params = replace(P, link_mass_kg=0.0, link_inertia_kg_m2=0.0, motor_inertia_kg_m2=1e9,
                     link_damping_nms_per_rad=0.0)
    h, n = 1e-4, 20000
    out = _free_run(params, [0.0, 1e-4, 0.0, 0.0], 140.0, h, n)
    q2 = out[:, 1]
    ups = np.flatnonzero((q2[:-1] < 0) & (q2[1:] >= 0))
    # interpolate the zero crossings
    tc = (ups + (-q2[ups]) / (q2[ups + 1] - q2[ups])) * h
    freq = 1.0 / np.mean(np.diff(tc))
    assert freq == pytest.approx(math.sqrt(140.0 / 0.08) / (2 * math.pi), rel=1e-4)
    assert freq == pytest.approx(6.65, abs=0.01)


def test_tip_deflection_inverts_eq_17():
    q2 = np.linspace(-0.2, 0.2, 11)
    d = tip_deflection(P, q2)
    np.testing.assert_allclose(torsion_from_tip_deflection(P, d), q2, atol=1e-15)
    assert tip_deflection(P, 0.001) == pytest.approx(P.prb_gamma * P.flexible_length_m * 0.001,
                                                     rel=1e-6)


@pytest.mark.parametrize(
    ("call", "needle"),
    [
        (lambda: mass_matrix(P, [0.0, math.nan]), "q must be finite"),
        (lambda: mass_matrix(P, [0.0, 0.0, 0.0]), "q must have a last axis of length 2"),
        (lambda: forward_dynamics(P, [0, 0], [0, 0], 0.0, -5.0), "k_link_n_per_m must be > 0"),
        (lambda: forward_dynamics(P, [0, 0], [0, math.inf], 0.0, 5.0), "qdot must be finite"),
        (lambda: forward_dynamics(P, [0, 0], [0, 0], math.nan, 5.0), "tau must be finite"),
        (lambda: tip_deflection(P, 2.0), "q2 must satisfy"),
    ],
)
def test_bad_input_names_the_argument(call, needle):
    with pytest.raises(ValueError, match=needle):
        call()
