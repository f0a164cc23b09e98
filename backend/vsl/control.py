"""The three discrete-time controllers of §3: FL-PD, + ESO, + deflection feedback (eqs. 24–56).

All three compute the motor torque by nominal input–output feedback linearisation (eq. 32),

    τ = M̄ v + C̄1 q̇1 + C̄2 q̇2 + K̄,   M̄ = M11 − M12²/M22,  C̄1 = C11 − M12 C21/M22,
    C̄2 = C12,  K̄ = −4 M12 K q2 / M22  (− M12 d_l q̇2 / M22 for the link damping d_l we model),

from *nominal* parameters, once per cycle with zero-order hold, and differ in v:

- ``PD``:      v = q̈d − K_P (q1 − qd) − K_D (q̇1 − q̇d)                           (eq. 26)
- ``PDESO``:   the same minus the disturbance estimate x̂3 of a linear ESO              (eq. 42)
- ``PDESODF``: plus the deflection feedback u_s = (M22/M21)(α1 y1 + α2 y2),
               y1 = q2/ε − h_s, y2 = q̇2, ε = M22/(4K), h_s = −(M21 q̈1 + C21 q̇1)/M22  (eqs. 49–55)
               with q̈1 = v̄ + x̂3 on the slow manifold (eq. 50; the paper's eq. 52 has v̄ alone,
               kept as ``slow_manifold="paper"``)

Choices the paper leaves open, made here: the ESO is discretised by pole mapping on the exact
zero-order-hold model of the extended plant (``eso_discretization="pole_mapped"``; forward Euler
and a held-input integration are available for comparison, see :func:`eso_matrices`);
the controller uses the ESO's x̂2 as q̇1 when it has an ESO, else a first-order low-passed
backward difference of the encoder; q̇2 is the low-passed difference of q2 from the strain gauges
(eq. 17); K is the nominal PRB stiffness from the measured pressure (eqs. 18, 2).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Literal, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vsl import _kernels as k
from vsl._jit import njit
from vsl._kernels import ModelCoefficients
from vsl._validate import InvalidParameter, check_finite, check_positive, finite_array, state_vector
from vsl.model import model_coefficients
from vsl.params import RigParams

ControllerKind = Literal["PD", "PDESO", "PDESODF"]
CONTROLLER_KINDS: tuple[str, ...] = ("PD", "PDESO", "PDESODF")



class ControllerConfig(NamedTuple):
    """A controller's constants, as the compiled step reads them (built by
    :func:`controller_config`)."""

    kind: int
    """0: PD, 1: PDESO, 2: PDESODF (the index in :data:`CONTROLLER_KINDS`)."""
    kp: float
    """K_P [1/s²]."""
    kd: float
    """K_D [1/s]."""
    alpha1: float
    """α1 of the deflection feedback [-]."""
    alpha2: float
    """α2 of the deflection feedback [1/s]."""
    torque_limit_nm: float
    """The torque command's saturation [N·m]."""
    derivative_filter: float
    """Gain 1 − e^(−2π f_c dt) of the first-order low-pass on differentiated signals [-]."""
    phi: NDArray[np.float64]
    """Φ (3 × 3) of the discrete ESO x̂[k+1] = Φ x̂[k] + Γ [v, y]."""
    gamma: NDArray[np.float64]
    """Γ (3 × 2) of the discrete ESO."""
    coeffs: ModelCoefficients
    """The nominal model the controller believes."""
    dt_s: float
    """Control period [s]."""
    manifold_with_disturbance: bool
    """h_s from v̄ + x̂3 (True) or from v̄ alone as eq. (52) is printed (False)."""


CONTROLLER_STATE = np.dtype([
    ("x1", np.float64), ("x2", np.float64), ("x3", np.float64),  # ESO: q̂1, q̂̇1, d̂
    ("q1_prev", np.float64), ("q1_rate", np.float64),  # last q1, low-passed q̇1
    ("q2_prev", np.float64), ("q2_rate", np.float64),  # last q2, low-passed q̇2
    ("initialised", np.bool_),
])
"""The controller's memory between cycles (a one-element structured array)."""


def new_controller_state() -> NDArray[np.void]:
    """Fresh controller memory: the first step initialises it from its measurement."""
    return np.zeros(1, dtype=CONTROLLER_STATE)


@dataclass(frozen=True)
class ControllerGains:
    """Gains of the motion controllers; defaults are the paper's motion test (§4.2)."""

    kp: float = 25.0
    """K_P [1/s²]."""
    kd: float = 10.0
    """K_D [1/s]."""
    eso_gains: tuple[float, float, float] = (3000.0, 3.0e6, 2.0e9)
    """L = [β1, β2, β3] of the ESO [1/s, 1/s², 1/s³] (poles −2000, −500 ± 866j rad/s)."""
    alpha1: float = 0.5
    """α1 of the deflection feedback [-] (needs α1 + 1 > 0)."""
    alpha2: float = 8.0
    """α2 of the deflection feedback [1/s] (needs α2 > 0)."""
    derivative_cutoff_hz: float = 100.0
    """Cut-off of the low-pass on differentiated encoder and strain-gauge signals [Hz].
    Assumption; the paper does not say how it obtains q̇1 and q̇2."""
    slow_manifold: Literal["paper", "with_disturbance"] = "with_disturbance"
    """How the slow manifold h_s of eq. (52) is computed.

    ``"with_disturbance"`` (default): from v̄ + x̂3, the hub acceleration of the slow system
    (50), q̈1 = v̄ + d. ``"paper"``: from v̄ alone, as eqs. (48)–(52) are written, which took
    q̈1 = v in the internal dynamics (45) and so dropped d. Then u_s = α1 v̄ at rest, the
    ESO's compensation is scaled by 1 + α1, a disturbance d leaves an error α1 d / ((1+α1) K_P),
    and at 2 kHz the loop is unstable for K_L ≳ 3000 N/m (experiments/README.md)."""
    eso_discretization: Literal["pole_mapped", "euler", "zoh_input"] = "pole_mapped"
    """How the continuous ESO (41) is discretised at the control rate (see :func:`eso_matrices`)."""

    def __post_init__(self) -> None:
        check_positive("kp", self.kp)
        check_positive("kd", self.kd)
        if len(self.eso_gains) != 3:
            raise InvalidParameter(
                "eso_gains", f"eso_gains must have 3 entries, got {len(self.eso_gains)}")
        for i, g in enumerate(self.eso_gains):
            check_positive(f"eso_gains[{i}]", g)
        if check_finite("alpha1", self.alpha1) <= -1.0:
            raise InvalidParameter("alpha1", f"alpha1 must be > -1 (α1 + 1 > 0), got {self.alpha1}")
        check_positive("alpha2", self.alpha2)
        check_positive("derivative_cutoff_hz", self.derivative_cutoff_hz)
        if self.slow_manifold not in ("paper", "with_disturbance"):
            raise InvalidParameter(
                "slow_manifold", "slow_manifold must be 'paper' or 'with_disturbance', "
                             f"got {self.slow_manifold!r}")
        if self.eso_discretization not in ("pole_mapped", "euler", "zoh_input"):
            raise InvalidParameter(
                "eso_discretization", "eso_discretization must be 'pole_mapped', 'euler' or "
                f"'zoh_input', got {self.eso_discretization!r}")


def eso_matrices(
    eso_gains: tuple[float, float, float], dt_s: float, method: str = "pole_mapped"
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Discrete ESO x̂[k+1] = Φ x̂[k] + Γ [v[k], y[k]] for the observer (41) at step ``dt_s``.

    Methods
    -------
    ``"pole_mapped"`` (default)
        An observer of the exact zero-order-hold discretisation of the extended plant (39),
        x[k+1] = A_d x[k] + B_d v[k], with its gain placed (Ackermann) so that the observer's
        poles are e^{λ_i dt} for the continuous poles λ_i of A − LC. The separation principle then
        holds exactly in discrete time.
    ``"euler"``
        Forward Euler of (41): Φ = I + dt (A − LC), Γ = dt [B, L].
    ``"zoh_input"``
        (41) integrated exactly with v and y held over the step. Shown for the record: with the
        paper's gains at 2 kHz it destabilises the PD+ESO loop (spectral radius ≈ 1.015),
        because holding y delays the measurement by half a step.
    """
    check_positive("dt_s", dt_s)
    lg = np.asarray(eso_gains, dtype=np.float64).reshape(3, 1)
    a = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0]])
    c = np.array([[1.0, 0.0, 0.0]])
    b = np.array([[0.0], [1.0], [0.0]])
    a_cl = a - lg @ c  # A − LC, eq. (41)
    if method == "euler":
        return np.eye(3) + dt_s * a_cl, dt_s * np.hstack([b, lg])
    if method == "zoh_input":
        aug = np.zeros((5, 5))
        aug[:3, :3], aug[:3, 3:] = a_cl, np.hstack([b, lg])
        import scipy.linalg  # here: it costs every process 0.2 s to import, and only this uses it

        e = scipy.linalg.expm(aug * dt_s)
        return e[:3, :3], e[:3, 3:]
    if method != "pole_mapped":
        raise InvalidParameter(
            "method", f"method must be 'pole_mapped', 'euler' or 'zoh_input', got {method!r}")
    h = dt_s
    a_d = np.array([[1.0, h, h * h / 2], [0.0, 1.0, h], [0.0, 0.0, 1.0]])  # e^{A h}
    b_d = np.array([[h * h / 2], [h], [0.0]])
    z = np.exp(np.linalg.eigvals(a_cl) * h)
    coeffs = np.real(np.poly(z))
    phi_a = sum(ci * np.linalg.matrix_power(a_d, 3 - i) for i, ci in enumerate(coeffs))
    obs = np.vstack([c, c @ a_d, c @ a_d @ a_d])
    l_d = phi_a @ np.linalg.solve(obs, np.array([[0.0], [0.0], [1.0]]))  # Ackermann
    return a_d - l_d @ c, np.hstack([b_d, l_d])


def controller_config(
    kind: str, gains: ControllerGains, nominal: RigParams, rate_hz: float
) -> ControllerConfig:
    """The constants the compiled step reads, for a controller at ``rate_hz``."""
    if kind not in CONTROLLER_KINDS:
        raise InvalidParameter(
            "controller", f"controller must be one of {CONTROLLER_KINDS}, got {kind!r}")
    dt = 1.0 / check_positive("rate_hz", rate_hz)
    phi, gam = (m.copy() for m in _eso_matrices_remembered(tuple(gains.eso_gains), dt,
                                                          gains.eso_discretization))
    return ControllerConfig(
        kind=CONTROLLER_KINDS.index(kind), kp=gains.kp, kd=gains.kd, alpha1=gains.alpha1,
        alpha2=gains.alpha2, torque_limit_nm=nominal.motor_torque_limit_nm,
        derivative_filter=1.0 - math.exp(-2.0 * math.pi * gains.derivative_cutoff_hz * dt),
        phi=np.ascontiguousarray(phi), gamma=np.ascontiguousarray(gam),
        coeffs=model_coefficients(nominal), dt_s=dt,
        manifold_with_disturbance=gains.slow_manifold == "with_disturbance")


@lru_cache(maxsize=64)
def _eso_matrices_remembered(
    eso_gains: tuple[float, float, float], dt_s: float, method: str
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """:func:`eso_matrices`, remembered (a pure function of its arguments; every run builds
    its controller, and the same few gains and rates come back run after run). Callers copy
    what it returns."""
    return eso_matrices(eso_gains, dt_s, method)


@njit
def controller_step(cfg, state, q1_m, q2_m, k_link_m, qd, qd_dot, qd_ddot):
    """One control cycle: update the memory ``state[0]`` and return the torque command [N·m]."""
    dt = cfg.dt_s
    coeffs = cfg.coeffs
    kind = cfg.kind
    st = state[0]
    if not st.initialised:
        st.x1, st.x2, st.x3 = q1_m, 0.0, 0.0
        st.q1_prev, st.q2_prev = q1_m, q2_m
        st.q1_rate, st.q2_rate = 0.0, 0.0
        st.initialised = True
    f = cfg.derivative_filter
    st.q1_rate += f * ((q1_m - st.q1_prev) / dt - st.q1_rate)
    st.q2_rate += f * ((q2_m - st.q2_prev) / dt - st.q2_rate)
    st.q1_prev, st.q2_prev = q1_m, q2_m
    q1d = st.q1_rate if kind == 0 else st.x2
    q2d = st.q2_rate

    v = qd_ddot - cfg.kp * (q1_m - qd) - cfg.kd * (q1d - qd_dot)  # eq. (26)
    if kind >= 1:
        v -= st.x3  # eq. (42)
    if kind == 2:
        _, m12, m22 = k.mass_entries(coeffs, q2_m)
        _, _, c21 = k.coriolis_entries(coeffs, q2_m, q1d, q2d)
        eps = m22 / k.spring_coefficient(coeffs, k_link_m)  # eq. (46)
        # v̄ + d̂ (eq. 50) or v̄ (eq. 52 as printed)
        q1dd_slow = v + st.x3 if cfg.manifold_with_disturbance else v
        h_s = -(m12 * q1dd_slow + c21 * q1d) / m22  # eq. (52)
        y1 = q2_m / eps - h_s
        y2 = q2d
        v += m22 / m12 * (cfg.alpha1 * y1 + cfg.alpha2 * y2)  # eqs. (49), (55)
    m_bar, bias = k.linearizing_terms(coeffs, q2_m, q1d, q2d, k_link_m)
    tau = m_bar * v + bias  # eq. (32)
    tau_max = cfg.torque_limit_nm
    tau = min(max(tau, -tau_max), tau_max)

    if kind >= 1:  # ESO update with v actually applied (eq. 41)
        v_applied = (tau - bias) / m_bar
        phi, gam = cfg.phi, cfg.gamma
        x1, x2, x3 = st.x1, st.x2, st.x3
        st.x1 = phi[0, 0] * x1 + phi[0, 1] * x2 + phi[0, 2] * x3 \
            + gam[0, 0] * v_applied + gam[0, 1] * q1_m
        st.x2 = phi[1, 0] * x1 + phi[1, 1] * x2 + phi[1, 2] * x3 \
            + gam[1, 0] * v_applied + gam[1, 1] * q1_m
        st.x3 = phi[2, 0] * x1 + phi[2, 1] * x2 + phi[2, 2] * x3 \
            + gam[2, 0] * v_applied + gam[2, 1] * q1_m
    return tau


def feedback_linearizing_torque(
    params: RigParams, q: ArrayLike, qdot: ArrayLike, k_link_n_per_m: ArrayLike, v: ArrayLike
) -> NDArray[np.float64]:
    """Motor torque [N·m] of eq. (24) that gives the hub the acceleration ``v`` [rad/s²].

    With the true parameters, ``forward_dynamics(params, q, qdot, tau, k)[..., 0] == v``.
    """
    qv, qd = state_vector("q", q), state_vector("qdot", qdot)
    kl = finite_array("k_link_n_per_m", k_link_n_per_m)
    if np.any(kl <= 0):
        raise InvalidParameter(
            "k_link_n_per_m", f"k_link_n_per_m must be > 0 N/m, got min {float(np.min(kl))}")
    m_bar, bias = k.linearizing_terms.py_func(
        model_coefficients(params), qv[..., 1], qd[..., 0], qd[..., 1], kl
    )
    return np.asarray(m_bar * finite_array("v", v) + bias)


@dataclass
class Controller:
    """A motion controller stepping at ``rate_hz`` with nominal parameters ``nominal``.

    Examples
    --------
    >>> ctl = Controller("PDESODF")
    >>> tau = ctl.step(q1_rad=0.0, q2_rad=0.0, k_link_n_per_m=3900.0,
    ...                qd_rad=0.0, qd_dot_rad_s=0.0, qd_ddot_rad_s2=0.0)
    """

    kind: ControllerKind = "PDESODF"
    gains: ControllerGains = field(default_factory=ControllerGains)
    nominal: RigParams = field(default_factory=RigParams)
    rate_hz: float = 2000.0

    def __post_init__(self) -> None:
        self.config = controller_config(self.kind, self.gains, self.nominal, self.rate_hz)
        self.state = new_controller_state()

    def reset(self) -> None:
        """Forget all estimates; the next step re-initialises from its measurement."""
        self.state = new_controller_state()

    def step(
        self,
        q1_rad: float,
        q2_rad: float,
        k_link_n_per_m: float,
        qd_rad: float,
        qd_dot_rad_s: float,
        qd_ddot_rad_s2: float,
    ) -> float:
        """Torque command [N·m] for measured q1, q2, link stiffness and the reference."""
        for name, value in (("q1_rad", q1_rad), ("q2_rad", q2_rad), ("qd_rad", qd_rad),
                            ("qd_dot_rad_s", qd_dot_rad_s), ("qd_ddot_rad_s2", qd_ddot_rad_s2)):
            check_finite(name, value)
        check_positive("k_link_n_per_m", k_link_n_per_m)
        return float(controller_step(self.config, self.state, q1_rad, q2_rad, k_link_n_per_m,
                                     qd_rad, qd_dot_rad_s, qd_ddot_rad_s2))

    @property
    def disturbance_estimate(self) -> float:
        """The ESO's x̂3, the generalised disturbance d of eq. (38) [rad/s²] (0 for PD)."""
        return float(self.state[0]["x3"])

    @property
    def velocity_estimate(self) -> float:
        """The q̇1 the controller uses [rad/s]."""
        return float(self.state[0]["q1_rate"] if self.kind == "PD" else self.state[0]["x2"])
