"""Local stability of the sampled closed loop: the spectral radius of one control cycle's Jacobian.

The closed loop is a discrete map z[k+1] = F(z[k]) over the plant state [q1, q2, q̇1, q̇2] and the
controller's memory (ESO state and the derivative filters). Linearised about rest at q = 0 with a
constant link stiffness, it is stable when every eigenvalue of ∂F/∂z lies inside the unit circle.
F is the simulator's own step (the compiled controller and RK4 plant, without friction or sensor
imperfections), differentiated by central differences.
"""

from __future__ import annotations

import numpy as np

from vsl import _sim_kernel as sk
from vsl._validate import check_positive
from vsl.control import STATE_SIZE, ControllerGains, ControllerKind, controller_config
from vsl.model import model_coefficients
from vsl.params import RigParams

_CTL_MEMORY = (0, 1, 2, 3, 4, 5, 6)  # x̂1..3, q1_prev, q̇1 filter, q2_prev, q̇2 filter


def _one_cycle(z: np.ndarray, coeffs: np.ndarray, cfg: np.ndarray, k_link: float,
               n_sub: int, dt: float) -> np.ndarray:
    x = np.append(z[:4], 0.0)
    st = np.zeros(STATE_SIZE)
    st[list(_CTL_MEMORY)] = z[4:]
    st[-1] = 1.0  # initialised
    tau = sk.controller_step(cfg, st, x[0], x[1], k_link, 0.0, 0.0, 0.0)
    for _ in range(n_sub):
        sk.rk4_step(coeffs, x, tau, 0.0, 0.0, 1.0, k_link, k_link, k_link, dt / n_sub)
    return np.concatenate([x[:4], st[list(_CTL_MEMORY)]])


def closed_loop_spectral_radius(
    controller: ControllerKind,
    k_link_n_per_m: float,
    rate_hz: float = 2000.0,
    gains: ControllerGains | None = None,
    params: RigParams | None = None,
    plant_substeps: int = 4,
) -> float:
    """Largest |eigenvalue| of the sampled closed loop linearised at rest (< 1: stable).

    Parameters
    ----------
    controller : "PD", "PDESO" or "PDESODF"
    k_link_n_per_m : float
        Constant lateral link stiffness [N/m].
    rate_hz : float
        Control rate [Hz].
    gains, params : optional
        Controller gains and rig (the controller's model is exact here).
    """
    check_positive("k_link_n_per_m", k_link_n_per_m)
    gains = ControllerGains() if gains is None else gains
    params = RigParams() if params is None else params
    cfg = controller_config(controller, gains, params, rate_hz)
    coeffs = model_coefficients(params)
    dt = 1.0 / rate_hz
    n = 4 + len(_CTL_MEMORY)
    jac = np.empty((n, n))
    base = np.zeros(n)
    for i in range(n):
        h = 1e-7
        e = np.zeros(n)
        e[i] = h
        up = _one_cycle(base + e, coeffs, cfg, k_link_n_per_m, plant_substeps, dt)
        down = _one_cycle(base - e, coeffs, cfg, k_link_n_per_m, plant_substeps, dt)
        jac[:, i] = (up - down) / (2 * h)
    if controller == "PD":  # the ESO's memory is unused by PD: leave out its frozen states
        keep = [i for i in range(n) if i not in (4, 5, 6)]
        jac = jac[np.ix_(keep, keep)]
    return float(np.max(np.abs(np.linalg.eigvals(jac))))
