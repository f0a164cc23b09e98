"""Closed-loop simulation of the paper's motion test (§4.2) with a realistic, imperfect plant.

The reference comes from :mod:`vsl.planning`; the stiffness is scheduled from the planned speed
(eq. 88), turned into a pressure command by inverting eq. (18), and reached through a first-order
regulator lag. The controller (:mod:`vsl.control`) runs at the control rate with zero-order hold
on nominal parameters; the plant (:mod:`vsl.model` plus motor friction) is integrated by RK4 with
``plant_substeps`` steps per control cycle. Sensors: a quantised encoder on q1, strain gauges
giving the tip deflection with Gaussian noise, and the pressure transducer.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from concurrent.futures import Executor
from dataclasses import dataclass, field
from typing import Any, Literal, overload

import numpy as np
from numpy.typing import NDArray

from vsl import _sim_kernel as sk
from vsl._parallel import parallel_map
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

CHANNELS: tuple[str, ...] = tuple(sk.MOTION_RECORD.names or ())
"""Names (with units) of the recorded channels, in the order of ``MotionResult.data`` columns."""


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


@dataclass(frozen=True)
class MotionMetrics:
    """Summary figures of a motion run."""

    tracking_error_max_rad: float
    """max |q1 − q_d| over the run [rad]."""
    tracking_error_rms_rad: float
    """RMS of q1 − q_d over the run [rad]."""
    final_error_rad: float
    """|q1 − q_d| at the end of the run [rad]."""
    tip_deflection_rms_mm: float
    """ψ of eq. (89) over the whole run [mm]."""
    tip_deflection_max_mm: float
    """max |δ_t| [mm]."""
    peak_speed_rad_s: float
    """max |q̇1| [rad/s], to compare with VC."""
    peak_torque_nm: float
    """max |τ| [N·m]."""
    planned_duration_s: float
    """Duration of the planned trajectory [s]."""


@dataclass(frozen=True)
class MotionResult:
    """A simulated motion run: the samples at the control rate and the summary metrics.

    ``data`` has one row per control cycle and the columns of :data:`CHANNELS`, stored as
    float32 (metrics are computed in float64 before the cast).
    """

    experiment: MotionExperiment
    trajectory: Reference
    sample_rate_hz: float
    data: NDArray[np.float32]
    metrics: MotionMetrics
    controller_params: RigParams | None = None
    """The model the controller was built on, before the experiment's nominal-error factors
    (``None``: the plant's own parameters, as :func:`simulate_motion` does by default).
    :func:`vsl.identify.identify` keeps this controller while it varies the plant."""

    @property
    def t(self) -> NDArray[np.float64]:
        """Sample times [s]."""
        return np.arange(self.data.shape[0]) / self.sample_rate_hz

    def __getattr__(self, name: str) -> NDArray[np.float32]:
        if name in CHANNELS:
            return self.data[:, CHANNELS.index(name)]
        raise AttributeError(name)

    @property
    def nbytes(self) -> int:
        """Memory held by the samples [bytes]."""
        return int(self.data.nbytes)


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


def simulate_motion(experiment: MotionExperiment | None = None,
                    params: RigParams | None = None, *,
                    controller_params: RigParams | None = None) -> MotionResult:
    """Simulate one motion test on the plant ``params`` (default: the paper's rig).

    The controller believes ``controller_params`` (default: ``params``) scaled by the
    experiment's nominal-error factors; pass the lab's model here to simulate a rig whose true
    parameters differ from what its controller was built on.
    """
    exp = MotionExperiment() if experiment is None else experiment
    params = RigParams() if params is None else params
    ctl = params if controller_params is None else controller_params
    traj, out = simulate_motion_samples(exp, params, controller_params=ctl)
    return MotionResult(exp, traj, exp.control_rate_hz, out.astype(np.float32),
                        motion_metrics(out, traj), controller_params=ctl)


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


def simulate_motion_samples(
    exp: MotionExperiment, params: RigParams, *, controller_params: RigParams | None = None,
    tip_measurement_m: NDArray[np.float64] | None = None,
) -> tuple[Reference, NDArray[np.float64]]:
    """The planned reference and the float64 samples (columns :data:`CHANNELS`) of a run."""
    from vsl.stepper import MotionStepper  # the stepper builds on this module

    stepper = MotionStepper(exp, params, controller_params=controller_params,
                            tip_measurement_m=tip_measurement_m)
    return stepper.trajectory, stepper.run_to_end()


def motion_metrics(out: NDArray[np.float64], traj: Reference) -> MotionMetrics:
    """Metrics of recorded samples (columns :data:`CHANNELS`) of a run planned as ``traj``."""
    if not np.all(np.isfinite(out)):
        raise FloatingPointError("the simulation diverged (non-finite state); "
                                 "lower the gains or raise plant_substeps")
    col = {name: out[:, i] for i, name in enumerate(CHANNELS)}
    err = col["q1_rad"] - col["q1_ref_rad"]
    tip = col["tip_deflection_m"]
    return MotionMetrics(
        tracking_error_max_rad=float(np.max(np.abs(err))),
        tracking_error_rms_rad=float(np.sqrt(np.mean(err**2))),
        final_error_rad=float(abs(err[-1])),
        tip_deflection_rms_mm=float(np.sqrt(np.mean(tip**2))) * 1e3,  # eq. (89)
        tip_deflection_max_mm=float(np.max(np.abs(tip))) * 1e3,
        peak_speed_rad_s=float(np.max(np.abs(col["q1_dot_rad_s"]))),
        peak_torque_nm=float(np.max(np.abs(col["torque_nm"]))),
        planned_duration_s=traj.duration_s,
    )


def _simulate_pair(args: tuple[MotionExperiment, RigParams]) -> MotionResult:
    return simulate_motion(*args)


def _simulate_metrics(args: tuple[MotionExperiment, RigParams]) -> MotionMetrics:
    traj, out = simulate_motion_samples(*args)
    return motion_metrics(out, traj)


@overload
def simulate_many(experiments: Sequence[MotionExperiment], *, params: RigParams | None = ...,
                  workers: int | None = ..., executor: Executor | None = ...,
                  metrics_only: Literal[False] = ...) -> list[MotionResult]: ...
@overload
def simulate_many(experiments: Sequence[MotionExperiment], *, params: RigParams | None = ...,
                  workers: int | None = ..., executor: Executor | None = ...,
                  metrics_only: Literal[True]) -> list[MotionMetrics]: ...
def simulate_many(
    experiments: Sequence[MotionExperiment],
    *,
    params: RigParams | None = None,
    workers: int | None = None,
    executor: Executor | None = None,
    metrics_only: bool = False,
) -> list[MotionResult] | list[MotionMetrics]:
    """Simulate a sweep of motion experiments in parallel; results keep the input order.

    Parameters
    ----------
    experiments : sequence of MotionExperiment
    params : RigParams, optional
        The plant for every run (default: the paper's rig).
    workers : int, optional
        Local worker processes; default ``os.cpu_count()``. ``1`` runs in this process (as
        does any call from a daemonic process, e.g. inside a Dask worker).
    executor : concurrent.futures.Executor, optional
        Where to run instead of a local pool, e.g. ``distributed.Client(...).get_executor()``
        for a Dask cluster. Runs travel in batches.
    metrics_only : bool
        Return each run's :class:`MotionMetrics` only, without its samples (a few hundred
        bytes per run instead of ~0.5 MB).
    """
    params = RigParams() if params is None else params
    exps = list(experiments)
    for i, e in enumerate(exps):
        if not isinstance(e, MotionExperiment):
            raise InvalidParameter(
                "experiments",
                f"experiments[{i}] must be a MotionExperiment, got {type(e).__name__}")
    fn: Callable[[tuple[MotionExperiment, RigParams]], Any] = (
        _simulate_metrics if metrics_only else _simulate_pair)
    return parallel_map(fn, [(e, params) for e in exps], workers, executor)
