"""Compiled open-loop impact of the contact fit: the impact loop's arm, contact and head
(:func:`vsl._impact_kernel._rk4`), driven by a recorded motor torque instead of the controller.

Only the torque's source differs from :func:`vsl._impact_kernel.run_impact`: the plant, the
contact law and the head are the same code, so a contact law fitted here is the law the impact
simulation (and the interlock's prediction) runs.
"""

from __future__ import annotations

import numpy as np

from vsl._impact_kernel import _rk4, contact_force
from vsl._jit import njit


@njit
def open_loop_impact(plant, hc, k_link, tau, y0, n_sub, out):
    """Fill ``out`` (rows × 4: contact force [N], head acceleration [m/s²], q1 [rad], tip
    deflection [m]) from the arm and head state ``y0`` (q1, q2, q̇1, q̇2, x_h, v_h) for the
    recorded torque ``tau`` (one value per control cycle [N·m], held over the cycle).

    Each cycle takes ``n_sub`` RK4 steps of ``plant.dt_s / n_sub``; a row is recorded every
    ``hc.record_every`` steps, from the state before the step (as ``run_impact`` records).
    The link stiffness ``k_link`` [N/m] is held (the regulator's pressure is, during an impact).
    """
    coeffs = plant.coeffs
    fc, fv, veps = (plant.coulomb_friction_nm, plant.viscous_friction_nms_per_rad,
                    plant.friction_smoothing_rad_s)
    h = plant.dt_s / n_sub
    gl = coeffs.gamma_l
    y = (y0[0], y0[1], y0[2], y0[3], y0[4], y0[5])
    row = 0
    for i in range(tau.shape[0]):
        torque = tau[i] + plant.disturbance_torque_nm
        for sub in range(n_sub):
            if sub % hc.record_every == 0 and row < out.shape[0]:
                q1, q2, w1, w2, xh, vh = y
                f, _, _, _ = contact_force(hc, q1, q2, w1, w2, xh, vh)
                out[row, 0] = f
                out[row, 1] = (f - hc.neck_stiffness_n_per_m * xh
                               - hc.neck_damping_n_s_per_m * vh) / hc.mass_kg
                out[row, 2] = q1
                out[row, 3] = gl * np.tan(q2)
                row += 1
            y = _rk4(coeffs, hc, y, torque, fc, fv, veps, k_link, h)
