"""Compiled closed-loop loop of the motion test: controller at the control rate, RK4 plant below it.

The plant state is [q1, q2, q̇1, q̇2, p] with p the regulator's pressure [Pa]; within one control
cycle the torque command is held (zero-order hold) and the plant takes ``n_sub`` RK4 steps.
The pressure follows its command through an exact first-order lag per sub-step, and the link
stiffness over a sub-step is eq. (18) at the sub-step's starting pressure.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from vsl import _kernels as k
from vsl.control import S_X3, controller_step

# plant configuration vector layout
P_FC, P_FV, P_VEPS, P_TAU_MAX, P_LAG, P_ENC, P_NSUB, P_DT, P_DIST = range(9)
P_COEF = 9
PLANT_CFG_SIZE = 15
# recorded channels
(CH_Q1, CH_Q1_REF, CH_Q1_DOT, CH_Q1_DOT_REF, CH_Q2, CH_TIP, CH_TAU, CH_K_LINK, CH_PRESSURE,
 CH_DIST) = range(10)
N_CHANNELS = 10


@njit(cache=True)
def _derivs(coeffs, q2, qd1, qd2, tau_motor, k_link, fc, fv, veps):
    friction = fv * qd1 + fc * np.tanh(qd1 / veps)
    a1, a2 = k.accelerations(coeffs, q2, qd1, qd2, tau_motor - friction, k_link)
    return qd1, qd2, a1, a2


@njit(cache=True)
def rk4_step(coeffs, x, tau, k_link, fc, fv, veps, h):
    """Advance x = [q1, q2, q̇1, q̇2] (in place) by one RK4 step of length h [s]."""
    q1, q2, w1, w2 = x[0], x[1], x[2], x[3]
    k1 = _derivs(coeffs, q2, w1, w2, tau, k_link, fc, fv, veps)
    k2 = _derivs(coeffs, q2 + 0.5 * h * k1[1], w1 + 0.5 * h * k1[2], w2 + 0.5 * h * k1[3],
                 tau, k_link, fc, fv, veps)
    k3 = _derivs(coeffs, q2 + 0.5 * h * k2[1], w1 + 0.5 * h * k2[2], w2 + 0.5 * h * k2[3],
                 tau, k_link, fc, fv, veps)
    k4 = _derivs(coeffs, q2 + h * k3[1], w1 + h * k3[2], w2 + h * k3[3],
                 tau, k_link, fc, fv, veps)
    x[0] = q1 + h / 6.0 * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0])
    x[1] = q2 + h / 6.0 * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1])
    x[2] = w1 + h / 6.0 * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2])
    x[3] = w2 + h / 6.0 * (k1[3] + 2.0 * k2[3] + 2.0 * k3[3] + k4[3])


@njit(cache=True)
def integrate_free(coeffs, x0, tau, k_link, h, n_steps, out):
    """Open-loop plant, constant torque and stiffness, no friction: out[i] = state after i steps."""
    x = x0.copy()
    out[0] = x
    for i in range(n_steps):
        rk4_step(coeffs, x, tau, k_link, 0.0, 0.0, 1.0, h)
        out[i + 1] = x


@njit(cache=True)
def run_motion(plant, ctl_cfg, ctl_state, x, ref, p_cmd, gauge_noise, out):
    """Run len(p_cmd) control cycles from plant state x (5 entries); fill out[:, :N_CHANNELS]."""
    coeffs = plant[P_COEF:P_COEF + 6]
    gl = coeffs[k.GAMMA_L]
    fc, fv, veps = plant[P_FC], plant[P_FV], plant[P_VEPS]
    n_sub = int(plant[P_NSUB])
    h = plant[P_DT] / n_sub
    decay = 1.0 - np.exp(-h / plant[P_LAG]) if plant[P_LAG] > 0.0 else 1.0
    enc = plant[P_ENC]
    tau_max = plant[P_TAU_MAX]
    tau_dist = plant[P_DIST]
    for i in range(p_cmd.shape[0]):
        q1_m = np.round(x[0] / enc) * enc if enc > 0.0 else x[0]
        tip = gl * np.tan(x[1])
        q2_m = np.arctan((tip + gauge_noise[i]) / gl)  # eq. (17)
        k_meas = k.link_stiffness(x[4])
        tau = controller_step(ctl_cfg, ctl_state, q1_m, q2_m, k_meas,
                              ref[i, 0], ref[i, 1], ref[i, 2])
        tau = min(max(tau, -tau_max), tau_max)
        out[i, CH_Q1], out[i, CH_Q1_REF], out[i, CH_Q1_DOT] = x[0], ref[i, 0], x[2]
        out[i, CH_Q1_DOT_REF], out[i, CH_Q2], out[i, CH_TIP] = ref[i, 1], x[1], tip
        out[i, CH_TAU], out[i, CH_K_LINK], out[i, CH_PRESSURE] = tau, k_meas, x[4]
        out[i, CH_DIST] = ctl_state[S_X3]
        for _ in range(n_sub):
            k_link = k.link_stiffness(x[4])
            rk4_step(coeffs, x, tau + tau_dist, k_link, fc, fv, veps, h)
            x[4] += (p_cmd[i] - x[4]) * decay
