"""Scalar kernels of the PRBM dynamics, compiled by numba for the simulator.

Each kernel is plain arithmetic over floats, so its ``py_func`` also broadcasts over numpy
arrays: ``vsl.model`` calls the ``py_func`` for its public array API and the simulator calls the
compiled version, and every equation is written once, here.

``coeffs`` is a :class:`ModelCoefficients` record, built once by
:func:`vsl.model.model_coefficients`; kernels read its fields by name.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from vsl._jit import njit


class ModelCoefficients(NamedTuple):
    """The constants of the PRBM model (eq. 8 and the springs of eq. 2), by name."""

    alpha: float
    """α of eq. (8) [kg·m²]."""
    beta: float
    """β of eq. (8) [kg·m²]."""
    delta: float
    """δ of eq. (8) [kg·m²]."""
    spring_per_k_link: float
    """K / K_L = ¼ γ² L² [m²]: the PRB spring per unit lateral link stiffness (eq. 2)."""
    damping: float
    """The link's internal viscous damping d_l [N·m·s/rad]."""
    gamma_l: float
    """γL [m], the length of the flexible segment of the PRBM."""


@njit
def link_stiffness(pressure_pa):
    """Lateral link stiffness K_L [N/m] at pressure difference p [Pa], eq. (18)."""
    return 264.3 + 2982.4 * np.exp(2.87e-6 * pressure_pa) - 3081.2 * np.exp(-2.85e-4 * pressure_pa)


@njit
def mass_entries(coeffs, q2):
    """M11, M12 (= M21), M22 of eq. (8): M11 = α + 2β cos q2, M12 = δ + β cos q2, M22 = δ."""
    c2 = np.cos(q2)
    m11 = coeffs.alpha + 2.0 * coeffs.beta * c2
    m12 = coeffs.delta + coeffs.beta * c2
    m22 = coeffs.delta + 0.0 * c2
    return m11, m12, m22


@njit
def coriolis_entries(coeffs, q2, qd1, qd2):
    """C11, C12, C21 of eqs. (12), (15) with h = −β sin q2 (C22 = 0, eq. 16)."""
    h = -coeffs.beta * np.sin(q2)
    return h * qd2, h * (qd1 + qd2), -h * qd1


@njit
def spring_coefficient(coeffs, k_link):
    """4K [N·m/rad], the combined stiffness of the four PRB springs, K = ¼ K_L γ² L² (eq. 2)."""
    return 4.0 * coeffs.spring_per_k_link * k_link


@njit
def accelerations(coeffs, q2, qd1, qd2, tau, k_link):
    """q̈ from eq. (16), M q̈ = [τ, 0] − C q̇ − [0, 4K q2] − [0, d q̇2], by a closed-form 2×2 solve."""
    return accelerations_forced(coeffs, q2, qd1, qd2, tau, 0.0, k_link)


@njit
def accelerations_forced(coeffs, q2, qd1, qd2, tau1, tau2, k_link):
    """q̈ of eq. (16) with generalised forces [τ1, τ2] (motor torque plus contact forces)."""
    m11, m12, m22 = mass_entries(coeffs, q2)
    c11, c12, c21 = coriolis_entries(coeffs, q2, qd1, qd2)
    r1 = tau1 - c11 * qd1 - c12 * qd2
    r2 = tau2 - c21 * qd1 - spring_coefficient(coeffs, k_link) * q2 - coeffs.damping * qd2
    det = m11 * m22 - m12 * m12
    return (m22 * r1 - m12 * r2) / det, (m11 * r2 - m12 * r1) / det


@njit
def linearizing_terms(coeffs, q2, qd1, qd2, k_link):
    """M̄ and the bias b of eqs. (23)–(24): τ = M̄ v + b makes q̈1 = v.

    M̄ = M11 − M12²/M22 and b = C̄1 q̇1 + C̄2 q̇2 + K̄ with C̄1 = C11 − M12 C21/M22, C̄2 = C12,
    K̄ = −4 M12 K q2/M22, extended by the link damping term −M12 d_l q̇2/M22 when d_l > 0.
    """
    m11, m12, m22 = mass_entries(coeffs, q2)
    c11, c12, c21 = coriolis_entries(coeffs, q2, qd1, qd2)
    four_k = spring_coefficient(coeffs, k_link)
    m_bar = m11 - m12 * m12 / m22
    bias = (c11 - m12 * c21 / m22) * qd1 + c12 * qd2 \
        - m12 * (four_k * q2 + coeffs.damping * qd2) / m22
    return m_bar, bias


@njit
def energy(coeffs, q2, qd1, qd2, k_link):
    """Total energy T + U [J]: ½ q̇ᵀ M q̇ (eq. 7) + 2K q2² (eq. 9)."""
    m11, m12, m22 = mass_entries(coeffs, q2)
    kinetic = 0.5 * (m11 * qd1 * qd1 + 2.0 * m12 * qd1 * qd2 + m22 * qd2 * qd2)
    return kinetic + 0.5 * spring_coefficient(coeffs, k_link) * q2 * q2
