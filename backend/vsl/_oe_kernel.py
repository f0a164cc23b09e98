"""Compiled open-loop plant of the output-error fit: the motion loop's plant, driven by a
recorded torque instead of the controller, restarted at the start of every window.

The plant is :mod:`vsl._sim_kernel`'s (its :func:`~vsl._sim_kernel.rk4_step` and the pressure
regulator's first-order lag, solved exactly, with eq. (18) at the RK4 stages' times); only the
torque's source differs. The regulator's pressure runs on through the whole run (it does not
depend on the arm's motion); the arm's state (q1, q2, q̇1, q̇2) is set at each window's start.
"""

from __future__ import annotations

import numpy as np

from vsl import _kernels as k
from vsl._jit import njit
from vsl._sim_kernel import regulator_substep, rk4_step


@njit
def open_loop_windows(plant, tau, p_cmd, p0, starts, x0, out):
    """Fill ``out`` (n × 4: q1, q2, q̇1, q̇2 at the start of each control cycle) for the
    recorded motor torque ``tau`` (n values, held over each cycle [N·m]) and the pressure
    command ``p_cmd`` (n values [Pa]) from the regulator at ``p0`` [Pa].

    ``starts`` (ascending, ``starts[0] == 0``) are the cycles where a window begins; at
    ``starts[w]`` the arm's state is set to ``x0[w]`` (q1, q2, q̇1, q̇2). ``plant`` is a
    :class:`vsl._sim_kernel.PlantConfig` (its sensors are not used).
    """
    coeffs = plant.coeffs
    fc, fv, veps = (plant.coulomb_friction_nm, plant.viscous_friction_nms_per_rad,
                    plant.friction_smoothing_rad_s)
    n_sub = plant.substeps
    h = plant.dt_s / n_sub
    lag = plant.pressure_lag_s
    decay_mid = np.exp(-0.5 * h / lag) if lag > 0.0 else 0.0
    decay_end = decay_mid * decay_mid
    tau_dist = plant.disturbance_torque_nm
    p = p0
    if lag <= 0.0:
        p = p_cmd[0]
    k_now = k.link_stiffness(p)
    q1 = q2 = w1 = w2 = 0.0
    w = -1
    for i in range(tau.shape[0]):
        if w + 1 < starts.shape[0] and starts[w + 1] == i:
            w += 1
            q1, q2, w1, w2 = x0[w, 0], x0[w, 1], x0[w, 2], x0[w, 3]
        out[i, 0], out[i, 1], out[i, 2], out[i, 3] = q1, q2, w1, w2
        target = p_cmd[i]
        for _ in range(n_sub):
            p, k_now, k_mid, k_end = regulator_substep(p, target, k_now, lag, decay_mid,
                                                       decay_end)
            q1, q2, w1, w2 = rk4_step(coeffs, q1, q2, w1, w2, tau[i] + tau_dist, fc, fv, veps,
                                      k_now, k_mid, k_end, h)
            k_now = k_end
