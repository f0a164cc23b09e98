"""PRBM Euler–Lagrange model of the single-link VSL robot (paper eqs. 3–17).

Generalised coordinates q = [q1, q2]: q1 the motor (hub) angle [rad], q2 the torsion angle of the
PRB joints [rad]. The link is parallel-guided: each side is three rigid segments of lengths
(1−γ)L/2, γL, (1−γ)L/2 joined by two torsion springs of stiffness K (eq. 2); both sides deflect
alike, so one q2 describes the vibration. With a = r_b + (1−γ)L/2, b = γL/2, c = r_p + (1−γ)L and
d = γL the inertia matrix (eq. 8) is

    M11 = α + 2β cos q2,  M12 = M21 = δ + β cos q2,  M22 = δ,
    α = 2 m_l (a² + b²) + m_p (c² + d²) + I_h + I_p + 2 I_L,
    β = 2 m_l a b + m_p c d,
    δ = 2 m_l b² + m_p d² + 2 I_L,

and the dynamics (eq. 16) are M q̈ + C q̇ + [0, 4K q2 + d_l q̇2] = [τ, 0], where d_l is the link's
internal viscous damping (an addition the paper mentions but does not model).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vsl import _kernels as k
from vsl._validate import InvalidParameter, finite_array, state_vector
from vsl.params import RigParams

FloatArray = NDArray[np.float64]


def model_coefficients(params: RigParams) -> k.ModelCoefficients:
    """The constants of the model, α, β, δ, ¼γ²L², d_l and γL (see the module docstring)."""
    gamma, length = params.prb_gamma, params.flexible_length_m
    a = params.hub_radius_m + 0.5 * (1.0 - gamma) * length  # eq. (3)
    b = 0.5 * gamma * length
    c = params.payload_radius_m + (1.0 - gamma) * length  # eq. (4)
    d = gamma * length
    ml, mp, il = params.link_mass_kg, params.payload_mass_kg, params.link_inertia
    alpha = (
        2 * ml * (a * a + b * b)
        + mp * (c * c + d * d)
        + params.motor_inertia_kg_m2
        + params.payload_inertia_kg_m2
        + 2 * il
    )
    beta = 2 * ml * a * b + mp * c * d
    delta = 2 * ml * b * b + mp * d * d + 2 * il
    return k.ModelCoefficients(alpha=float(alpha), beta=float(beta), delta=float(delta),
                               spring_per_k_link=0.25 * d * d,
                               damping=params.link_damping_nms_per_rad, gamma_l=d)


def _k_link(k_link_n_per_m: ArrayLike) -> FloatArray:
    kl = finite_array("k_link_n_per_m", k_link_n_per_m)
    if np.any(kl <= 0):
        raise InvalidParameter(
            "k_link_n_per_m", f"k_link_n_per_m must be > 0 N/m, got min {float(np.min(kl))}")
    return kl


def mass_matrix(params: RigParams, q: ArrayLike) -> FloatArray:
    """Inertia matrix M(q) of eq. (8) [kg·m²], shape ``(..., 2, 2)`` for q of shape ``(..., 2)``."""
    qv = state_vector("q", q)
    m11, m12, m22 = k.mass_entries.py_func(model_coefficients(params), qv[..., 1])
    return np.stack([np.stack([m11, m12], -1), np.stack([m12, m22], -1)], -2)


def coriolis_matrix(params: RigParams, q: ArrayLike, qdot: ArrayLike) -> FloatArray:
    """C(q, q̇) from the Christoffel symbols (eqs. 12, 15) [kg·m²/s], shape ``(..., 2, 2)``.

    Uses the standard symbols c_ijk = ½(∂m_kj/∂q_i + ∂m_ki/∂q_j − ∂m_ij/∂q_k) (the paper's eq. 12
    has a typo in the second term), so that Ṁ − 2C is skew-symmetric.
    """
    qv, qd = state_vector("q", q), state_vector("qdot", qdot)
    c11, c12, c21 = k.coriolis_entries.py_func(
        model_coefficients(params), qv[..., 1], qd[..., 0], qd[..., 1]
    )
    zero = np.zeros_like(c11)
    return np.stack([np.stack([c11, c12], -1), np.stack([c21, zero], -1)], -2)


def spring_torque(params: RigParams, q: ArrayLike, k_link_n_per_m: ArrayLike) -> FloatArray:
    """Generalised spring force φ(q) = [0, 4K q2] of eq. (14) [N·m], shape ``(..., 2)``."""
    qv = state_vector("q", q)
    four_k = k.spring_coefficient.py_func(model_coefficients(params), _k_link(k_link_n_per_m))
    return np.stack([np.zeros_like(qv[..., 1] * four_k), four_k * qv[..., 1]], -1)


def forward_dynamics(
    params: RigParams,
    q: ArrayLike,
    qdot: ArrayLike,
    tau: ArrayLike,
    k_link_n_per_m: ArrayLike,
) -> FloatArray:
    """Accelerations q̈ [rad/s²] of eq. (16) for motor torque ``tau`` [N·m], shape ``(..., 2)``.

    Includes the link damping ``params.link_damping_nms_per_rad``; motor friction is not part
    of the rig model (the simulator adds it as an imperfection).
    """
    qv, qd = state_vector("q", q), state_vector("qdot", qdot)
    t = finite_array("tau", tau)
    a1, a2 = k.accelerations.py_func(
        model_coefficients(params), qv[..., 1], qd[..., 0], qd[..., 1], t, _k_link(k_link_n_per_m)
    )
    a1, a2 = np.broadcast_arrays(a1, a2)
    return np.stack([a1, a2], -1)


def total_energy(
    params: RigParams, q: ArrayLike, qdot: ArrayLike, k_link_n_per_m: ArrayLike
) -> FloatArray | float:
    """Kinetic plus elastic energy T + U [J] (eqs. 7, 9)."""
    qv, qd = state_vector("q", q), state_vector("qdot", qdot)
    e = k.energy.py_func(
        model_coefficients(params), qv[..., 1], qd[..., 0], qd[..., 1], _k_link(k_link_n_per_m)
    )
    e = np.asarray(e, dtype=np.float64)
    return float(e) if e.ndim == 0 else e


def tip_deflection(params: RigParams, q2: ArrayLike) -> FloatArray | float:
    """Tip deflection δ_t = γL tan q2 [m], the inverse of eq. (17), q2 = arctan(δ_t / γL)."""
    q = finite_array("q2", q2)
    if np.any(np.abs(q) >= np.pi / 2):
        raise InvalidParameter("q2", "q2 must satisfy |q2| < π/2 rad for eq. (17)")
    d = params.prb_gamma * params.flexible_length_m * np.tan(q)
    return float(d) if d.ndim == 0 else d


def torsion_from_tip_deflection(
    params: RigParams, tip_deflection_m: ArrayLike
) -> FloatArray | float:
    """PRB torsion angle q2 [rad] from the measured tip deflection [m] (eq. 17)."""
    d = finite_array("tip_deflection_m", tip_deflection_m)
    q = np.arctan(d / (params.prb_gamma * params.flexible_length_m))
    return float(q) if q.ndim == 0 else q
