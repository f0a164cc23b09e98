"""Compiled impact phase: the arm (PRBM + controller) against a dummy head on a neck spring.

State x = [q1, q2, q̇1, q̇2, p, x_h, v_h]: the arm, the regulator's pressure p [Pa] (held: the
stiffness is constant during the short impact) and the head's displacement and velocity along the
tangent of the tip's path at the contact angle θ_h. The penetration of the tip into the head is

    δ = c sin(q1 − θ_h) + d sin(q1 + q2 − θ_h) − x_h,   c = r_p + (1−γ)L, d = γL,

the Hunt–Crossley contact force F = k δ^n (1 + λ δ̇) for δ > 0 (never pulling), and it acts on the
arm as the generalised force −F ∂δ/∂q and on the head as +F. The head obeys
m_h ẍ_h = F − k_neck x_h − c_neck ẋ_h.
"""

from __future__ import annotations

import numpy as np

from vsl import _kernels as k
from vsl import _sim_kernel as sk
from vsl._jit import njit
from vsl.control import S_X3, controller_step

# contact/head configuration vector
H_THETA, H_C, H_D, H_K, H_N, H_LAMBDA, H_MASS, H_KNECK, H_CNECK = range(9)
H_THRESHOLD, H_DELAY, H_REC_EVERY = 9, 10, 11
HEAD_CFG_SIZE = 12
# recorded channels (at the DAQ rate)
(I_FORCE, I_HEAD_ACC, I_HEAD_POS, I_HEAD_VEL, I_PEN, I_Q1, I_Q2, I_Q1_DOT, I_Q2_DOT, I_TIP,
 I_TAU, I_TIP_SPEED, I_DIST) = range(13)
N_IMPACT_CHANNELS = 13


@njit
def contact_force(hc, q1, q2, qd1, qd2, xh, vh):
    """Contact force F [N], ∂δ/∂q1, ∂δ/∂q2 and the penetration δ [m]."""
    s1 = q1 - hc[H_THETA]
    s2 = s1 + q2
    pen = hc[H_C] * np.sin(s1) + hc[H_D] * np.sin(s2) - xh
    j1 = hc[H_C] * np.cos(s1) + hc[H_D] * np.cos(s2)
    j2 = hc[H_D] * np.cos(s2)
    if pen <= 0.0:
        return 0.0, j1, j2, pen
    rate = j1 * qd1 + j2 * qd2 - vh
    f = hc[H_K] * pen ** hc[H_N] * (1.0 + hc[H_LAMBDA] * rate)
    return max(f, 0.0), j1, j2, pen


@njit
def _derivs(coeffs, hc, x, tau, fc, fv, veps, k_link):
    f, j1, j2, _ = contact_force(hc, x[0], x[1], x[2], x[3], x[5], x[6])
    friction = fv * x[2] + fc * np.tanh(x[2] / veps)
    a1, a2 = k.accelerations_forced(coeffs, x[1], x[2], x[3], tau - friction - f * j1,
                                    -f * j2, k_link)
    ah = (f - hc[H_KNECK] * x[5] - hc[H_CNECK] * x[6]) / hc[H_MASS]
    return x[2], x[3], a1, a2, x[6], ah


@njit
def _rk4(coeffs, hc, x, tau, fc, fv, veps, k_link, h):
    y = x.copy()
    d1 = _derivs(coeffs, hc, y, tau, fc, fv, veps, k_link)
    idx = (0, 1, 2, 3, 5, 6)
    for m in range(6):
        y[idx[m]] = x[idx[m]] + 0.5 * h * d1[m]
    d2 = _derivs(coeffs, hc, y, tau, fc, fv, veps, k_link)
    for m in range(6):
        y[idx[m]] = x[idx[m]] + 0.5 * h * d2[m]
    d3 = _derivs(coeffs, hc, y, tau, fc, fv, veps, k_link)
    for m in range(6):
        y[idx[m]] = x[idx[m]] + h * d3[m]
    d4 = _derivs(coeffs, hc, y, tau, fc, fv, veps, k_link)
    for m in range(6):
        x[idx[m]] += h / 6.0 * (d1[m] + 2.0 * d2[m] + 2.0 * d3[m] + d4[m])


@njit
def run_impact(plant, coeffs, hc, ctl_cfg, ctl_state, x, ref, gauge_noise, dt, n_sub, t0, out):
    """Run len(ref) control cycles with contact; record every ``hc[H_REC_EVERY]`` sub-steps.

    Returns the time the motor torque was cut [s] (or −1 if the threshold was never crossed).
    """
    fc, fv, veps = plant[sk.P_FC], plant[sk.P_FV], plant[sk.P_VEPS]
    enc, tau_max, tau_dist = plant[sk.P_ENC], plant[sk.P_TAU_MAX], plant[sk.P_DIST]
    gl = coeffs[k.GAMMA_L]
    h = dt / n_sub
    rec_every = int(hc[H_REC_EVERY])
    k_link = k.link_stiffness(x[4])
    t_detect = -1.0
    t_cut = -1.0
    row = 0
    for i in range(ref.shape[0]):
        t = t0 + i * dt
        if t_cut >= 0.0 and t >= t_cut:
            tau = 0.0
        else:
            q1_m = np.round(x[0] / enc) * enc if enc > 0.0 else x[0]
            tip = gl * np.tan(x[1])
            q2_m = np.arctan((tip + gauge_noise[i]) / gl)
            tau = controller_step(ctl_cfg, ctl_state, q1_m, q2_m, k_link,
                                  ref[i, 0], ref[i, 1], ref[i, 2])
            tau = min(max(tau, -tau_max), tau_max)
        for s in range(n_sub):
            if s % rec_every == 0 and row < out.shape[0]:
                f, j1, j2, pen = contact_force(hc, x[0], x[1], x[2], x[3], x[5], x[6])
                if t_detect < 0.0 and f > hc[H_THRESHOLD]:
                    t_detect = t + s * h
                    t_cut = t_detect + hc[H_DELAY]
                out[row, I_FORCE] = f
                out[row, I_HEAD_ACC] = (f - hc[H_KNECK] * x[5] - hc[H_CNECK] * x[6]) / hc[H_MASS]
                out[row, I_HEAD_POS], out[row, I_HEAD_VEL], out[row, I_PEN] = x[5], x[6], pen
                out[row, I_Q1], out[row, I_Q2], out[row, I_Q1_DOT] = x[0], x[1], x[2]
                out[row, I_Q2_DOT] = x[3]
                out[row, I_TIP] = gl * np.tan(x[1])
                out[row, I_TAU] = tau
                out[row, I_TIP_SPEED] = j1 * x[2] + j2 * x[3]
                out[row, I_DIST] = ctl_state[S_X3]
                row += 1
            _rk4(coeffs, hc, x, tau + tau_dist, fc, fv, veps, k_link, h)
    return t_cut
