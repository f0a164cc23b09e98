"""Compiled impact phase: the arm (PRBM + controller) against a dummy head on a neck spring.

State: the arm's (``_sim_kernel.PLANT_STATE``; the regulator's pressure is held, so the
stiffness is constant during the short impact) and the head's displacement x_h and velocity
v_h along the tangent of the tip's path at the contact angle θ_h. The penetration of the tip
into the head is

    δ = c sin(q1 − θ_h) + d sin(q1 + q2 − θ_h) − x_h,   c = r_p + (1−γ)L, d = γL,

the Hunt–Crossley contact force F = k δ^n (1 + λ δ̇) for δ > 0 (never pulling), and it acts on the
arm as the generalised force −F ∂δ/∂q and on the head as +F. The head obeys
m_h ẍ_h = F − k_neck x_h − c_neck ẋ_h.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from vsl import _kernels as k
from vsl._jit import njit
from vsl.control import controller_step


class HeadConfig(NamedTuple):
    """The contact law, the head on its neck and the torque cut-off, for the compiled loop."""

    theta_rad: float
    """θ_h: the hub angle at which the tip meets the head [rad]."""
    c_m: float
    """c = r_p + (1 − γ)L [m]."""
    d_m: float
    """d = γL [m]."""
    stiffness: float
    """k of the contact law [N/m^n]."""
    exponent: float
    """n of the contact law [-]."""
    damping_factor_s_per_m: float
    """λ of the contact law [s/m]."""
    mass_kg: float
    neck_stiffness_n_per_m: float
    neck_damping_n_s_per_m: float
    force_threshold_n: float
    """Contact force that cuts the motor torque [N]."""
    detection_delay_s: float
    record_every: int
    """Plant sub-steps per recorded sample."""
    contact_cut_s: float
    """Time after the first contact at which the torque is cut whatever the force [s]."""
    contact_cut_rad: float
    """Hub angle past θ_h (in the direction of the move) that cuts the torque [rad]."""


CUT_BY = ("force_threshold", "contact_time", "contact_angle")
"""What cut the motor torque: the codes ``run_impact`` returns (index + 1; 0: nothing)."""


IMPACT_RECORD = np.dtype([(name, np.float64) for name in (
    "contact_force_n", "head_accel_m_s2", "head_position_m", "head_velocity_m_s",
    "penetration_m", "q1_rad", "q2_rad", "q1_dot_rad_s", "q2_dot_rad_s", "tip_deflection_m",
    "torque_nm", "tip_speed_m_s", "disturbance_estimate_rad_s2")])
"""One recorded row of an impact run; ``vsl.impact.IMPACT_CHANNELS`` are its field names."""


@njit
def penetration(hc, q1, q2, xh):
    """The penetration δ [m] and the angles s1 = q1 − θ_h, s2 = s1 + q2 of its two terms."""
    s1 = q1 - hc.theta_rad
    s2 = s1 + q2
    return hc.c_m * np.sin(s1) + hc.d_m * np.sin(s2) - xh, s1, s2


@njit
def contact_force(hc, q1, q2, qd1, qd2, xh, vh):
    """Contact force F [N], ∂δ/∂q1, ∂δ/∂q2 and the penetration δ [m]."""
    pen, s1, s2 = penetration(hc, q1, q2, xh)
    j1 = hc.c_m * np.cos(s1) + hc.d_m * np.cos(s2)
    j2 = hc.d_m * np.cos(s2)
    if pen <= 0.0:
        return 0.0, j1, j2, pen
    rate = j1 * qd1 + j2 * qd2 - vh
    f = hc.stiffness * pen ** hc.exponent * (1.0 + hc.damping_factor_s_per_m * rate)
    return max(f, 0.0), j1, j2, pen


@njit
def _derivs(coeffs, hc, q1, q2, w1, w2, xh, vh, tau, fc, fv, veps, k_link):
    friction = fv * w1 + fc * np.tanh(w1 / veps)
    if penetration(hc, q1, q2, xh)[0] <= 0.0:
        # apart: no force, and contact_force's Jacobian (two cosines) is not needed
        # (f · ∂δ/∂q would only add a zero)
        f, tau1, tau2 = 0.0, tau - friction, 0.0
    else:
        f, j1, j2, _ = contact_force(hc, q1, q2, w1, w2, xh, vh)
        tau1, tau2 = tau - friction - f * j1, -f * j2
    a1, a2 = k.accelerations_forced(coeffs, q2, w1, w2, tau1, tau2, k_link)
    ah = (f - hc.neck_stiffness_n_per_m * xh - hc.neck_damping_n_s_per_m * vh) / hc.mass_kg
    return w1, w2, a1, a2, vh, ah


@njit
def _rk4(coeffs, hc, y, tau, fc, fv, veps, k_link, h):
    """y = (q1, q2, q̇1, q̇2, x_h, v_h) after one RK4 step of length h [s]."""
    d1 = _derivs(coeffs, hc, *y, tau, fc, fv, veps, k_link)
    y2 = (y[0] + 0.5 * h * d1[0], y[1] + 0.5 * h * d1[1], y[2] + 0.5 * h * d1[2],
          y[3] + 0.5 * h * d1[3], y[4] + 0.5 * h * d1[4], y[5] + 0.5 * h * d1[5])
    d2 = _derivs(coeffs, hc, *y2, tau, fc, fv, veps, k_link)
    y3 = (y[0] + 0.5 * h * d2[0], y[1] + 0.5 * h * d2[1], y[2] + 0.5 * h * d2[2],
          y[3] + 0.5 * h * d2[3], y[4] + 0.5 * h * d2[4], y[5] + 0.5 * h * d2[5])
    d3 = _derivs(coeffs, hc, *y3, tau, fc, fv, veps, k_link)
    y4 = (y[0] + h * d3[0], y[1] + h * d3[1], y[2] + h * d3[2],
          y[3] + h * d3[3], y[4] + h * d3[4], y[5] + h * d3[5])
    d4 = _derivs(coeffs, hc, *y4, tau, fc, fv, veps, k_link)
    w = h / 6.0
    return (y[0] + w * (d1[0] + 2.0 * d2[0] + 2.0 * d3[0] + d4[0]),
            y[1] + w * (d1[1] + 2.0 * d2[1] + 2.0 * d3[1] + d4[1]),
            y[2] + w * (d1[2] + 2.0 * d2[2] + 2.0 * d3[2] + d4[2]),
            y[3] + w * (d1[3] + 2.0 * d2[3] + 2.0 * d3[3] + d4[3]),
            y[4] + w * (d1[4] + 2.0 * d2[4] + 2.0 * d3[4] + d4[4]),
            y[5] + w * (d1[5] + 2.0 * d2[5] + 2.0 * d3[5] + d4[5]))


@njit
def run_impact(plant, hc, ctl_cfg, ctl_state, state, ref, gauge_noise, n_sub, t0, out):
    """Run len(ref) control cycles with contact from the arm ``state[0]`` and the head at rest;
    record every ``hc.record_every`` sub-steps into ``out`` (:data:`IMPACT_RECORD` rows).

    The torque is cut by whichever comes first (the rig-side bounds of every phase after the
    first contact): the force threshold crossed plus the detection delay; ``hc.contact_cut_s``
    after the first contact (force > 0); the hub ``hc.contact_cut_rad`` past θ_h. The last two
    are checked once per control cycle, as a rig's loop would.

    Returns (the time the motor torque was cut [s] or −1, what cut it: 1 + the index in
    :data:`CUT_BY`, or 0 if nothing did).
    """
    coeffs = plant.coeffs
    fc, fv, veps = (plant.coulomb_friction_nm, plant.viscous_friction_nms_per_rad,
                    plant.friction_smoothing_rad_s)
    enc, tau_max = plant.encoder_step_rad, plant.torque_limit_nm
    tau_dist = plant.disturbance_torque_nm
    gl = coeffs.gamma_l
    dt = plant.dt_s
    h = dt / n_sub
    rec_every = hc.record_every
    s0 = state[0]
    y = (s0.q1, s0.q2, s0.qd1, s0.qd2, 0.0, 0.0)
    k_link = k.link_stiffness(s0.pressure_pa)
    t_detect = -1.0
    t_cut = -1.0
    t_contact = -1.0
    cut_by = 0
    row = 0
    for i in range(ref.shape[0]):
        t = t0 + i * dt
        if t_cut < 0.0 or t < t_cut:  # the rig's own bounds past the contact
            if t_contact >= 0.0 and t - t_contact >= hc.contact_cut_s - 1e-12:
                t_cut, cut_by = t, 2
            elif y[0] - hc.theta_rad >= hc.contact_cut_rad:
                t_cut, cut_by = t, 3
        if t_cut >= 0.0 and t >= t_cut:
            tau = 0.0
        else:
            q1, q2 = y[0], y[1]  # the arm's angles of the state tuple
            q1_m = np.round(q1 / enc) * enc if enc > 0.0 else q1
            tip = gl * np.tan(q2)
            q2_m = np.arctan((tip + gauge_noise[i]) / gl)
            rf = ref[i]
            tau = controller_step(ctl_cfg, ctl_state, q1_m, q2_m, k_link,
                                  rf.q_rad, rf.qd_rad_s, rf.qdd_rad_s2)
            tau = min(max(tau, -tau_max), tau_max)
        for sub in range(n_sub):
            if sub % rec_every == 0 and row < out.shape[0]:
                q1, q2, w1, w2, xh, vh = y
                f, j1, j2, pen = contact_force(hc, q1, q2, w1, w2, xh, vh)
                if t_contact < 0.0 and f > 0.0:
                    t_contact = t + sub * h
                if t_detect < 0.0 and f > hc.force_threshold_n:
                    t_detect = t + sub * h
                    if t_cut < 0.0 or t_detect + hc.detection_delay_s < t_cut:
                        t_cut, cut_by = t_detect + hc.detection_delay_s, 1
                r = out[row]
                r.contact_force_n = f
                r.head_accel_m_s2 = (f - hc.neck_stiffness_n_per_m * xh
                                     - hc.neck_damping_n_s_per_m * vh) / hc.mass_kg
                r.head_position_m, r.head_velocity_m_s, r.penetration_m = xh, vh, pen
                r.q1_rad, r.q2_rad, r.q1_dot_rad_s, r.q2_dot_rad_s = q1, q2, w1, w2
                r.tip_deflection_m = gl * np.tan(q2)
                r.torque_nm = tau
                r.tip_speed_m_s = j1 * w1 + j2 * w2
                r.disturbance_estimate_rad_s2 = ctl_state[0].x3
                row += 1
            y = _rk4(coeffs, hc, y, tau + tau_dist, fc, fv, veps, k_link, h)
    return t_cut, cut_by
