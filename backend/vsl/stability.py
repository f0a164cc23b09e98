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
from vsl._kernels import ModelCoefficients
from vsl._validate import check_positive
from vsl.control import (
    ControllerConfig,
    ControllerGains,
    ControllerKind,
    controller_config,
    new_controller_state,
)
from vsl.model import model_coefficients
from vsl.params import RigParams

PLANT = ("q1", "q2", "qd1", "qd2")
"""The plant's share of the linearised state (fields of ``_sim_kernel.PLANT_STATE``)."""
MEMORY = ("x1", "x2", "x3", "q1_prev", "q1_rate", "q2_prev", "q2_rate")
"""The controller's share (fields of ``control.CONTROLLER_STATE``)."""
ESO_MEMORY = ("x1", "x2", "x3")
"""The ESO's memory, unused by PD (left out of PD's Jacobian, where it would stay frozen)."""


def _one_cycle(z: dict[str, float], coeffs: ModelCoefficients, cfg: ControllerConfig, k_link: float,
               n_sub: int, dt: float) -> dict[str, float]:
    st = new_controller_state()
    for name in MEMORY:
        st[0][name] = z[name]
    st[0]["initialised"] = True
    q1, q2, w1, w2 = (z[name] for name in PLANT)
    tau = sk.controller_step(cfg, st, q1, q2, k_link, 0.0, 0.0, 0.0)
    for _ in range(n_sub):
        q1, q2, w1, w2 = sk.rk4_step(coeffs, q1, q2, w1, w2, tau, 0.0, 0.0, 1.0,
                                     k_link, k_link, k_link, dt / n_sub)
    return {"q1": q1, "q2": q2, "qd1": w1, "qd2": w2,
            **{name: float(st[0][name]) for name in MEMORY}}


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
    names = [n for n in PLANT + MEMORY if controller != "PD" or n not in ESO_MEMORY]
    jac = np.empty((len(names), len(names)))
    rest = dict.fromkeys(PLANT + MEMORY, 0.0)
    h = 1e-7
    for i, name in enumerate(names):
        up = _one_cycle({**rest, name: h}, coeffs, cfg, k_link_n_per_m, plant_substeps, dt)
        down = _one_cycle({**rest, name: -h}, coeffs, cfg, k_link_n_per_m, plant_substeps, dt)
        jac[:, i] = [(up[n] - down[n]) / (2 * h) for n in names]
    return float(np.max(np.abs(np.linalg.eigvals(jac))))
