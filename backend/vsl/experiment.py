"""What a motion run is before it runs: the experiment, and the arrays and configurations the
compiled loop reads (the paper's motion test, §4.2).

:class:`MotionExperiment` describes a run; :func:`prepare_motion` turns it into a
:class:`MotionSetup`: the planned reference (:mod:`vsl.planning`) or sampled excitation, the
stiffness scheduled from the planned speed (eq. 88) and turned into a pressure command by
inverting eq. (18), the strain gauges' noise, and the controller's and the plant's
configurations. :mod:`vsl.stepper` runs a setup; :mod:`vsl.sim` runs experiments to the end.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from vsl import _sim_kernel as sk
from vsl._validate import InvalidParameter, check_finite, check_in_range, check_positive
from vsl.control import (
    CONTROLLER_KINDS,
    ControllerConfig,
    ControllerGains,
    ControllerKind,
    controller_config,
)
from vsl.excitation import Excitation, ExcitationProfile, excitation_profile
from vsl.imperfections import Imperfections
from vsl.model import model_coefficients
from vsl.params import RigParams
from vsl.planning import Trajectory, plan_rest_to_rest
from vsl.stiffness import (
    link_stiffness_from_pressure,
    pressure_from_link_stiffness,
    scheduled_link_stiffness,
)

Reference = Trajectory | ExcitationProfile
"""What a motion run follows: a planned rest-to-rest move or a sampled excitation."""


@dataclass(frozen=True)
class MotionExperiment:
    """A rest-to-rest motion test; ``MotionExperiment()`` is the paper's (eq. 87, §4.2)."""

    controller: ControllerKind = "PDESODF"
    """Which controller of §3 runs: "PD", "PDESO" or "PDESODF"."""
    target_angle_rad: float = math.pi
    """q_d [rad] (180°)."""
    v_max_rad_s: float = 1.0
    """VC [rad/s]."""
    a_max_rad_s2: float = 1.0
    """AC [rad/s²]."""
    j_max_rad_s3: float = 1.0
    """JC [rad/s³]."""
    gains: ControllerGains = field(default_factory=ControllerGains)
    stiffness_mode: Literal["scheduled", "constant"] = "scheduled"
    """"scheduled": eq. (88) on the planned speed; "constant": ``k_constant_n_per_m``."""
    k_min_n_per_m: float = 140.0
    """K_min of the schedule [N/m] (Table 1)."""
    k_max_n_per_m: float = 3900.0
    """K_max of the schedule [N/m] (Table 1)."""
    k_constant_n_per_m: float = 3900.0
    """Link stiffness in "constant" mode [N/m]."""
    control_rate_hz: float = 2000.0
    """Controller rate [Hz] (the paper's CompactRIO: 0.5 ms)."""
    plant_substeps: int = 1
    """RK4 steps of the plant per control cycle. One is enough at 2 kHz: against 32 sub-steps
    the motion test differs by < 2e-9 rad in q1 and < 2 nm in tip deflection (fourth-order
    convergence, tests/vsl/test_sim.py)."""
    settle_s: float = 1.0
    """Time simulated after the planned motion ends [s]."""
    imperfections: Imperfections = field(default_factory=Imperfections)
    seed: int = 0
    """Seed of the sensor noise."""
    excitation: Excitation | None = None
    """An identification reference (:mod:`vsl.excitation`) instead of the rest-to-rest move
    to ``target_angle_rad``; it holds its own constant stiffnesses, so ``stiffness_mode`` and
    the K values are then unused. VC, AC and JC bound it as they bound the move."""

    def __post_init__(self) -> None:
        if self.excitation is not None and not isinstance(self.excitation, Excitation):
            raise InvalidParameter(
                "excitation", f"excitation must be an Excitation or None, "
                f"got {type(self.excitation).__name__}")
        if self.controller not in CONTROLLER_KINDS:
            raise InvalidParameter(
                "controller",
                f"controller must be one of {CONTROLLER_KINDS}, got {self.controller!r}")
        if self.stiffness_mode not in ("scheduled", "constant"):
            raise InvalidParameter(
                "stiffness_mode", "stiffness_mode must be 'scheduled' or 'constant', "
                f"got {self.stiffness_mode!r}")
        check_finite("target_angle_rad", self.target_angle_rad)
        for name in ("v_max_rad_s", "a_max_rad_s2", "j_max_rad_s3", "k_min_n_per_m",
                     "k_max_n_per_m", "k_constant_n_per_m"):
            check_positive(name, getattr(self, name))
        if self.k_max_n_per_m < self.k_min_n_per_m:
            raise InvalidParameter("k_max_n_per_m", f"k_max_n_per_m must be ≥ k_min_n_per_m, got "
                             f"{self.k_max_n_per_m} < {self.k_min_n_per_m}")
        check_in_range("control_rate_hz", self.control_rate_hz, 10.0, 1e6)
        if not isinstance(self.plant_substeps, int) or not 1 <= self.plant_substeps <= 64:
            raise InvalidParameter(
                "plant_substeps", f"plant_substeps must be an integer in [1, 64], "
                             f"got {self.plant_substeps!r}")
        check_in_range("settle_s", self.settle_s, 0.0, 3600.0)
        if not isinstance(self.seed, int) or isinstance(self.seed, bool) or self.seed < 0:
            raise InvalidParameter("seed", f"seed must be an integer ≥ 0, got {self.seed!r}")


def plant_config(exp: MotionExperiment, params: RigParams) -> sk.PlantConfig:
    """The plant of a run as the compiled loop reads it: ``params`` plus the imperfections."""
    imp = exp.imperfections
    enc = imp.encoder_counts_per_rev
    return sk.PlantConfig(
        coulomb_friction_nm=imp.coulomb_friction_nm,
        viscous_friction_nms_per_rad=imp.viscous_friction_nms_per_rad,
        friction_smoothing_rad_s=imp.friction_smoothing_rad_s,
        torque_limit_nm=params.motor_torque_limit_nm, pressure_lag_s=imp.pressure_lag_s,
        encoder_step_rad=2 * math.pi / enc if enc > 0 else 0.0, substeps=exp.plant_substeps,
        dt_s=1.0 / exp.control_rate_hz, disturbance_torque_nm=imp.disturbance_torque_nm,
        coeffs=model_coefficients(params))


def pressure_schedule(
    speed_rad_s: NDArray[np.float64], exp: MotionExperiment, params: RigParams
) -> NDArray[np.float64]:
    """Pressure command [Pa] for the planned speeds: eq. (88), then eq. (18) inverted.

    Targets outside eq. (18)'s reachable range (below K_L(0 Pa) ≈ 165.5 N/m, e.g. Table 1's
    K_min = 140 N/m) are clipped to it: the regulator cannot go below 0 Pa.
    """
    if exp.excitation is not None:  # a stop during an excitation holds its stiffest level
        k_target = np.full_like(speed_rad_s, max(exp.excitation.stiffness_levels_n_per_m))
    elif exp.stiffness_mode == "constant":
        k_target = np.full_like(speed_rad_s, exp.k_constant_n_per_m)
    else:
        k_target = np.asarray(scheduled_link_stiffness(
            speed_rad_s, exp.v_max_rad_s, exp.k_min_n_per_m, exp.k_max_n_per_m))
    return _stiffness_to_pressure(k_target, params)


@dataclass(frozen=True)
class MotionSetup:
    """Everything the compiled loop needs for a run (see :func:`prepare_motion`)."""

    trajectory: Reference
    reference: NDArray[np.void]
    """One ``_sim_kernel.REFERENCE`` row per cycle: planned position [rad], velocity [rad/s],
    acceleration [rad/s²]."""
    pressure_command_pa: NDArray[np.float64]
    gauge_noise_m: NDArray[np.float64]
    controller_config: ControllerConfig
    plant_config: sk.PlantConfig
    initial_pressure_pa: float
    """The regulator's pressure at t = 0 (the arm rests at q = 0)."""


def _stiffness_to_pressure(k_target: NDArray[np.float64],
                           params: RigParams) -> NDArray[np.float64]:
    """Eq. (18) inverted, with the targets clipped to what the regulator reaches."""
    k_lo = float(link_stiffness_from_pressure(0.0))
    k_hi = float(link_stiffness_from_pressure(params.pressure_max_pa))
    return np.asarray(pressure_from_link_stiffness(np.clip(k_target, k_lo, k_hi),
                                                   params.pressure_max_pa))


def gauge_noise(exp: MotionExperiment, n: int) -> NDArray[np.float64]:
    """The strain gauges' noise [m] over the first ``n`` cycles of a run (seeded by the run)."""
    sd = exp.imperfections.strain_gauge_noise_m
    if sd <= 0:
        return np.zeros(n)
    return np.random.default_rng(exp.seed).normal(0.0, sd, n)


def prepare_motion(exp: MotionExperiment, params: RigParams,
                   controller_params: RigParams | None = None,
                   tip_measurement_m: NDArray[np.float64] | None = None) -> MotionSetup:
    """Plan the move (or sample the excitation) and build the reference, pressure command,
    noise and configurations. The controller is built on ``controller_params`` (default:
    ``params``) scaled by the experiment's nominal-error factors. ``tip_measurement_m`` (one
    value per cycle) replaces what the strain gauges read: the controller sees the recorded
    measurement instead of the plant's deflection plus noise."""
    imp = exp.imperfections
    rate = exp.control_rate_hz
    traj: Reference
    if exp.excitation is not None:
        traj = excitation_profile(exp.excitation, exp.v_max_rad_s, exp.a_max_rad_s2,
                                  exp.j_max_rad_s3, rate, exp.settle_s)
        pos, vel, acc = traj.position_rad, traj.velocity_rad_s, traj.acceleration_rad_s2
        n = pos.size
        p_cmd = _stiffness_to_pressure(traj.stiffness_n_per_m, params)
    else:
        traj = plan_rest_to_rest(exp.target_angle_rad, exp.v_max_rad_s, exp.a_max_rad_s2,
                                 exp.j_max_rad_s3)
        n = math.ceil((traj.duration_s + exp.settle_s) * rate) + 1
        pos, vel, acc, _ = traj.sample(np.arange(n) / rate)
        p_cmd = pressure_schedule(vel, exp, params)
    plant = plant_config(exp, params)
    if tip_measurement_m is None:
        noise = gauge_noise(exp, n)
    else:
        noise = np.ascontiguousarray(tip_measurement_m, dtype=np.float64)
        if noise.shape != (n,):
            raise InvalidParameter("tip_measurement_m", f"tip_measurement_m needs {n} values "
                                   f"(one per cycle), got shape {noise.shape}")
        plant = plant._replace(gauge_replay=True)
    believed = params if controller_params is None else controller_params
    nominal = believed.with_nominal_errors(imp.nominal_payload_scale, imp.nominal_inertia_scale)
    return MotionSetup(
        trajectory=traj,
        reference=sk.new_reference(pos, vel, acc),
        pressure_command_pa=p_cmd,
        gauge_noise_m=noise,
        controller_config=controller_config(exp.controller, exp.gains, nominal, rate),
        plant_config=plant,
        initial_pressure_pa=float(p_cmd[0]),
    )
