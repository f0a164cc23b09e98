"""Compiled closed-loop loop of the motion test: controller at the control rate, RK4 plant below it.

The plant state is [q1, q2, q̇1, q̇2, p] with p the regulator's pressure [Pa]; within one control
cycle the torque and pressure commands are held (zero-order hold) and the plant takes ``n_sub``
RK4 steps. The pressure follows its command through a first-order lag, solved exactly, and sets
the link stiffness by eq. (18) at the RK4 stages' times.
"""

from __future__ import annotations

import numpy as np

from vsl import _kernels as k
from vsl._jit import njit
from vsl.control import S_X3, controller_step

# plant configuration vector layout
P_FC, P_FV, P_VEPS, P_TAU_MAX, P_LAG, P_ENC, P_NSUB, P_DT, P_DIST = range(9)
P_COEF = 9
PLANT_CFG_SIZE = 15
# recorded channels
(CH_Q1, CH_Q1_REF, CH_Q1_DOT, CH_Q1_DOT_REF, CH_Q2, CH_TIP, CH_TAU, CH_K_LINK, CH_PRESSURE,
 CH_DIST) = range(10)
N_CHANNELS = 10


@njit
def _derivs(coeffs, q2, qd1, qd2, tau_motor, fc, fv, veps, k_link):
    friction = fv * qd1 + fc * np.tanh(qd1 / veps)
    a1, a2 = k.accelerations(coeffs, q2, qd1, qd2, tau_motor - friction, k_link)
    return qd1, qd2, a1, a2


@njit
def rk4_step(coeffs, x, tau, fc, fv, veps, k_start, k_mid, k_end, h):
    """Advance x = [q1, q2, q̇1, q̇2, ...] (in place) by one RK4 step of length h [s].

    ``k_start``, ``k_mid``, ``k_end`` are the link stiffness K_L [N/m] at the start, middle and
    end of the step (known in closed form from the pressure's first-order response).
    """
    q1, q2, w1, w2 = x[0], x[1], x[2], x[3]
    k1 = _derivs(coeffs, q2, w1, w2, tau, fc, fv, veps, k_start)
    k2 = _derivs(coeffs, q2 + 0.5 * h * k1[1], w1 + 0.5 * h * k1[2], w2 + 0.5 * h * k1[3],
                 tau, fc, fv, veps, k_mid)
    k3 = _derivs(coeffs, q2 + 0.5 * h * k2[1], w1 + 0.5 * h * k2[2], w2 + 0.5 * h * k2[3],
                 tau, fc, fv, veps, k_mid)
    k4 = _derivs(coeffs, q2 + h * k3[1], w1 + h * k3[2], w2 + h * k3[3],
                 tau, fc, fv, veps, k_end)
    x[0] = q1 + h / 6.0 * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0])
    x[1] = q2 + h / 6.0 * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1])
    x[2] = w1 + h / 6.0 * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2])
    x[3] = w2 + h / 6.0 * (k1[3] + 2.0 * k2[3] + 2.0 * k3[3] + k4[3])


@njit
def integrate_free(coeffs, x0, tau, k_link, h, n_steps, out):
    """Open-loop plant, constant torque and K_L, no friction: out[i] = state after i steps."""
    x = x0.copy()
    out[0] = x
    for i in range(n_steps):
        rk4_step(coeffs, x, tau, 0.0, 0.0, 1.0, k_link, k_link, k_link, h)
        out[i + 1] = x


# supervisor vector layout (see run_motion)
SUP_TRIP, SUP_RADIUS, SUP_TORQUE_ON = range(3)
SUP_SIZE = 3


@njit
def tip_angular_speed(gl, radius, q2, qd1, qd2):
    """Angular speed of the tip about the hub [rad/s]: q̇1 + δ̇_t / r, δ_t = γL tan q2 (eq. 17)."""
    t = np.tan(q2)
    return qd1 + gl * (1.0 + t * t) * qd2 / radius


@njit
def run_motion(plant, ctl_cfg, ctl_state, x, ref, p_cmd, gauge_noise, out, sup):
    """Run up to len(p_cmd) control cycles from plant state x (5 entries); fill out[:, :N_CHANNELS].

    ``sup`` = [trip speed [rad/s] (≤ 0: no supervision), tip radius [m], torque on (1/0)]. Before
    each cycle the hub speed |q̇1| and the tip's angular speed are compared with the trip speed;
    at the first cycle where either exceeds it the loop returns without running that cycle.
    With torque off the motor applies no torque (the controller still runs). Returns the
    number of cycles run (rows of ``out`` filled).
    """
    coeffs = plant[P_COEF:P_COEF + 6]
    gl = coeffs[k.GAMMA_L]
    fc, fv, veps = plant[P_FC], plant[P_FV], plant[P_VEPS]
    n_sub = int(plant[P_NSUB])
    h = plant[P_DT] / n_sub
    lag = plant[P_LAG]
    decay_mid = np.exp(-0.5 * h / lag) if lag > 0.0 else 0.0
    decay_end = decay_mid * decay_mid
    enc = plant[P_ENC]
    tau_max = plant[P_TAU_MAX]
    tau_dist = plant[P_DIST]
    trip, radius, torque_on = sup[SUP_TRIP], sup[SUP_RADIUS], sup[SUP_TORQUE_ON] != 0.0
    if lag <= 0.0:
        x[4] = p_cmd[0]
    k_now = k.link_stiffness(x[4])
    for i in range(p_cmd.shape[0]):
        if trip > 0.0 and (abs(x[2]) > trip
                           or abs(tip_angular_speed(gl, radius, x[1], x[2], x[3])) > trip):
            return i
        q1_m = np.round(x[0] / enc) * enc if enc > 0.0 else x[0]
        tip = gl * np.tan(x[1])
        q2_m = np.arctan((tip + gauge_noise[i]) / gl)  # eq. (17)
        tau = controller_step(ctl_cfg, ctl_state, q1_m, q2_m, k_now,
                              ref[i, 0], ref[i, 1], ref[i, 2])
        tau = min(max(tau, -tau_max), tau_max) if torque_on else 0.0
        out[i, CH_Q1], out[i, CH_Q1_REF], out[i, CH_Q1_DOT] = x[0], ref[i, 0], x[2]
        out[i, CH_Q1_DOT_REF], out[i, CH_Q2], out[i, CH_TIP] = ref[i, 1], x[1], tip
        out[i, CH_TAU], out[i, CH_K_LINK], out[i, CH_PRESSURE] = tau, k_now, x[4]
        out[i, CH_DIST] = ctl_state[S_X3]
        target = p_cmd[i]
        for _ in range(n_sub):
            # first-order regulator, solved exactly: p(s) = p_cmd + (p0 − p_cmd) e^(−s/lag)
            gap = x[4] - target
            if gap == 0.0:
                k_mid = k_end = k_now
            elif lag <= 0.0:
                x[4] = target
                k_mid = k_end = k_now = k.link_stiffness(target)
            else:
                k_mid = k.link_stiffness(target + gap * decay_mid)
                x[4] = target + gap * decay_end
                k_end = k.link_stiffness(x[4])
            rk4_step(coeffs, x, tau + tau_dist, fc, fv, veps, k_now, k_mid, k_end, h)
            k_now = k_end
    return p_cmd.shape[0]
