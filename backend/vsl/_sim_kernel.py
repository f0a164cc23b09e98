"""Compiled closed-loop loop of the motion test: controller at the control rate, RK4 plant below it.

The plant state (:data:`PLANT_STATE`) is q1, q2, q̇1, q̇2 and the regulator's pressure [Pa];
within one control cycle the torque and pressure commands are held (zero-order hold) and the
plant takes ``substeps`` RK4 steps. The pressure follows its command through a first-order lag,
solved exactly, and sets the link stiffness by eq. (18) at the RK4 stages' times.

Every kernel argument is a typed record built by one constructor: :class:`PlantConfig`
(``vsl.experiment.plant_config``), the controller's ``ControllerConfig`` and memory, the plant
state, :class:`Supervision`, and the output rows of :data:`MOTION_RECORD`, whose field names are
the recorded channels.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from vsl import _kernels as k
from vsl._jit import njit
from vsl._kernels import ModelCoefficients
from vsl.control import controller_step


class PlantConfig(NamedTuple):
    """The imperfect plant of a motion run, as the compiled loop reads it."""

    coulomb_friction_nm: float
    viscous_friction_nms_per_rad: float
    friction_smoothing_rad_s: float
    torque_limit_nm: float
    pressure_lag_s: float
    """Time constant of the pressure regulator [s] (0: it follows its command at once)."""
    encoder_step_rad: float
    """Quantisation step of the encoder [rad] (0: ideal)."""
    substeps: int
    """RK4 steps per control cycle."""
    dt_s: float
    """Control period [s]."""
    disturbance_torque_nm: float
    coeffs: ModelCoefficients
    """The true model of the plant."""
    encoder_offset_rad: float = 0.0
    """Where the encoder's counts sit: it reads round((q1 − offset)/step)·step + offset [rad]
    (identification draws it at random to see the effect of the encoder's resolution)."""
    gauge_replay: bool = False
    """False: the strain gauges read the plant's tip deflection plus ``gauge_noise``; True:
    ``gauge_noise`` *is* the reading (identification replays a recorded measurement)."""


class Supervision(NamedTuple):
    """The speed supervisor's settings for one call of :func:`run_motion`."""

    trip_rad_s: float
    """Hub or tip angular speed that stops the loop [rad/s] (≤ 0: not supervised)."""
    tip_radius_m: float
    """Joint axis to tip [m], to turn the tip's deflection rate into an angular speed."""
    torque_on: bool
    """False: the controller's torque is cut; the drive only brakes the hub (see below)."""
    brake_nms_per_rad: float
    """With the torque cut, the drive's dynamic braking τ = −b q̇1 (saturated at the torque
    limit) [N·m·s/rad]; 0 leaves the hub free."""


PLANT_STATE = np.dtype([("q1", np.float64), ("q2", np.float64), ("qd1", np.float64),
                        ("qd2", np.float64), ("pressure_pa", np.float64)])
"""The plant's state: angles [rad], rates [rad/s] and the regulator's pressure [Pa]."""

MOTION_RECORD = np.dtype([(name, np.float64) for name in (
    "q1_rad", "q1_ref_rad", "q1_dot_rad_s", "q1_dot_ref_rad_s", "q2_rad", "tip_deflection_m",
    "torque_nm", "k_link_n_per_m", "pressure_pa", "disturbance_estimate_rad_s2")])
"""One recorded row of a motion run; ``vsl.sim.CHANNELS`` are its field names."""

REFERENCE = np.dtype([("q_rad", np.float64), ("qd_rad_s", np.float64),
                      ("qdd_rad_s2", np.float64)])
"""One control cycle of the reference: planned position, velocity and acceleration."""


def new_plant_state(pressure_pa: float) -> NDArray[np.void]:
    """The plant at rest at q = 0 with the regulator at ``pressure_pa``."""
    x = np.zeros(1, dtype=PLANT_STATE)
    x[0]["pressure_pa"] = pressure_pa
    return x


def new_reference(pos: NDArray[np.float64], vel: NDArray[np.float64],
                  acc: NDArray[np.float64]) -> NDArray[np.void]:
    """A reference of :data:`REFERENCE` rows from sampled position, velocity, acceleration."""
    ref = np.empty(len(pos), dtype=REFERENCE)
    ref["q_rad"], ref["qd_rad_s"], ref["qdd_rad_s2"] = pos, vel, acc
    return ref


def as_columns(rows: NDArray[np.void]) -> NDArray[np.float64]:
    """Rows of :data:`MOTION_RECORD` (or any all-float64 record) as an (n, channels) array view."""
    return rows.view(np.float64).reshape(rows.shape[0], len(rows.dtype.names or ()))


@njit
def _derivs(coeffs, q2, qd1, qd2, tau_motor, fc, fv, veps, k_link):
    friction = fv * qd1 + fc * np.tanh(qd1 / veps)
    a1, a2 = k.accelerations(coeffs, q2, qd1, qd2, tau_motor - friction, k_link)
    return qd1, qd2, a1, a2


@njit
def rk4_step(coeffs, q1, q2, w1, w2, tau, fc, fv, veps, k_start, k_mid, k_end, h):
    """(q1, q2, q̇1, q̇2) after one RK4 step of length h [s] under motor torque ``tau``.

    ``k_start``, ``k_mid``, ``k_end`` are the link stiffness K_L [N/m] at the start, middle and
    end of the step (known in closed form from the pressure's first-order response).
    """
    k1 = _derivs(coeffs, q2, w1, w2, tau, fc, fv, veps, k_start)
    k2 = _derivs(coeffs, q2 + 0.5 * h * k1[1], w1 + 0.5 * h * k1[2], w2 + 0.5 * h * k1[3],
                 tau, fc, fv, veps, k_mid)
    k3 = _derivs(coeffs, q2 + 0.5 * h * k2[1], w1 + 0.5 * h * k2[2], w2 + 0.5 * h * k2[3],
                 tau, fc, fv, veps, k_mid)
    k4 = _derivs(coeffs, q2 + h * k3[1], w1 + h * k3[2], w2 + h * k3[3],
                 tau, fc, fv, veps, k_end)
    return (q1 + h / 6.0 * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0]),
            q2 + h / 6.0 * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1]),
            w1 + h / 6.0 * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2]),
            w2 + h / 6.0 * (k1[3] + 2.0 * k2[3] + 2.0 * k3[3] + k4[3]))


@njit
def integrate_free(coeffs, state, tau, k_link, h, n_steps, out):
    """Open-loop plant from ``state[0]``, constant torque and K_L, no friction:
    ``out[i]`` is the state after i steps (out has :data:`PLANT_STATE` rows)."""
    s = state[0]
    q1, q2, w1, w2 = s.q1, s.q2, s.qd1, s.qd2
    for i in range(n_steps + 1):
        r = out[i]
        r.q1, r.q2, r.qd1, r.qd2, r.pressure_pa = q1, q2, w1, w2, s.pressure_pa
        if i < n_steps:
            q1, q2, w1, w2 = rk4_step(coeffs, q1, q2, w1, w2, tau, 0.0, 0.0, 1.0,
                                      k_link, k_link, k_link, h)


@njit
def tip_angular_speed(gl, radius, q2, qd1, qd2):
    """Angular speed of the tip about the hub [rad/s]: q̇1 + δ̇_t / r, δ_t = γL tan q2 (eq. 17)."""
    t = np.tan(q2)
    return qd1 + gl * (1.0 + t * t) * qd2 / radius


@njit
def run_motion(plant, ctl_cfg, ctl_state, state, ref, p_cmd, gauge_noise, out, sup):
    """Run up to len(p_cmd) control cycles from the plant ``state[0]`` along ``ref``
    (:data:`REFERENCE` rows); fill ``out`` (:data:`MOTION_RECORD` rows).

    Before each cycle the hub speed |q̇1| and the tip's angular speed are compared with
    ``sup.trip_rad_s``; at the first cycle where either exceeds it the loop returns without
    running that cycle. With ``sup.torque_on`` false the motor applies no torque. Returns the
    number of cycles run (rows of ``out`` filled); ``state`` holds the plant after them.
    """
    coeffs = plant.coeffs
    gl = coeffs.gamma_l
    fc, fv, veps = (plant.coulomb_friction_nm, plant.viscous_friction_nms_per_rad,
                    plant.friction_smoothing_rad_s)
    n_sub = plant.substeps
    h = plant.dt_s / n_sub
    lag = plant.pressure_lag_s
    decay_mid = np.exp(-0.5 * h / lag) if lag > 0.0 else 0.0
    decay_end = decay_mid * decay_mid
    enc, enc_off = plant.encoder_step_rad, plant.encoder_offset_rad
    tau_max = plant.torque_limit_nm
    tau_dist = plant.disturbance_torque_nm
    trip, radius, torque_on = sup.trip_rad_s, sup.tip_radius_m, sup.torque_on
    brake = sup.brake_nms_per_rad
    replay = plant.gauge_replay
    s = state[0]
    q1, q2, w1, w2, p = s.q1, s.q2, s.qd1, s.qd2, s.pressure_pa
    if lag <= 0.0:
        p = p_cmd[0]
    k_now = k.link_stiffness(p)
    done = p_cmd.shape[0]
    for i in range(p_cmd.shape[0]):
        if trip > 0.0 and (abs(w1) > trip
                           or abs(tip_angular_speed(gl, radius, q2, w1, w2)) > trip):
            done = i
            break
        q1_m = np.round((q1 - enc_off) / enc) * enc + enc_off if enc > 0.0 else q1
        tip = gl * np.tan(q2)
        tip_m = gauge_noise[i] if replay else tip + gauge_noise[i]
        q2_m = np.arctan(tip_m / gl)  # eq. (17)
        rf = ref[i]
        tau = controller_step(ctl_cfg, ctl_state, q1_m, q2_m, k_now,
                              rf.q_rad, rf.qd_rad_s, rf.qdd_rad_s2)
        if not torque_on:
            tau = -brake * w1  # dynamic braking of the drive
        tau = min(max(tau, -tau_max), tau_max)
        r = out[i]
        r.q1_rad, r.q1_ref_rad, r.q1_dot_rad_s, r.q1_dot_ref_rad_s = q1, rf.q_rad, w1, rf.qd_rad_s
        r.q2_rad, r.tip_deflection_m, r.torque_nm, r.k_link_n_per_m = q2, tip, tau, k_now
        r.pressure_pa, r.disturbance_estimate_rad_s2 = p, ctl_state[0].x3
        target = p_cmd[i]
        for _ in range(n_sub):
            p, k_now, k_mid, k_end = regulator_substep(p, target, k_now, lag, decay_mid,
                                                       decay_end)
            q1, q2, w1, w2 = rk4_step(coeffs, q1, q2, w1, w2, tau + tau_dist, fc, fv, veps,
                                      k_now, k_mid, k_end, h)
            k_now = k_end
    s.q1, s.q2, s.qd1, s.qd2, s.pressure_pa = q1, q2, w1, w2, p
    return done


@njit
def regulator_substep(p, target, k_now, lag, decay_mid, decay_end):
    """One plant sub-step of the first-order pressure regulator, solved exactly:
    p(s) = p_cmd + (p0 − p_cmd) e^(−s/lag). Returns (p at its end, K_L at its start, middle
    and end) for the RK4 step over it."""
    gap = p - target
    if gap == 0.0:
        return p, k_now, k_now, k_now
    if lag <= 0.0:
        k_target = k.link_stiffness(target)
        return target, k_target, k_target, k_target
    k_mid = k.link_stiffness(target + gap * decay_mid)
    p_end = target + gap * decay_end
    return p_end, k_now, k_mid, k.link_stiffness(p_end)
