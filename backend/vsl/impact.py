"""The impact test of §4.3: the arm, at its planned speed, strikes a dummy head on a neck spring.

The arm runs the motion test's machinery (planner, stiffness schedule, controller, imperfect
plant) on a move whose constant-speed cruise passes the head; the head stands where the planned
trajectory is half-way through the cruise. Until shortly before contact the compiled motion loop
runs; from there the impact loop (:mod:`vsl._impact_kernel`) integrates arm, contact and head at
``plant_rate_hz`` and records at the DAQ rate (20 kS/s, the paper's NI 9222). When the measured
contact force first exceeds ``force_threshold_n`` the motor torque is cut after
``detection_delay_s`` (at the next control cycle).

Beyond the paper, the rig bounds every phase after the first contact on its own: a threshold the
contact never reaches (a soft cover, a slow strike, a mistyped value) would leave the motor
pressing the head for the whole record, so the torque is also cut ``contact_cut_s`` after the
first contact, or once the hub is ``contact_cut_rad`` past the contact angle, whichever comes
first. :attr:`ImpactMetrics.torque_cut_by` records which bound cut it.

Link modes: ``"CSL"`` holds K_max; ``"VSL"`` follows eq. (88), which at the cruise speed VC gives
K_min (clipped by eq. 18 to 165.5 N/m). Coverings: ``"rigid"`` (the bare arm on the head's
silicone skin) and ``"foam"`` (a foam pad on the arm); their contact laws are in
:data:`CONTACTS`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from concurrent.futures import Executor
from dataclasses import dataclass, field, replace
from typing import Any, Literal, overload

import numpy as np
from numpy.typing import NDArray

from vsl import _impact_kernel as ik
from vsl._parallel import parallel_map
from vsl._sim_kernel import as_columns
from vsl._validate import InvalidParameter, check_in_range, check_positive
from vsl.contact import CONTACTS, ContactLaw, HeadParams, contact_phases
from vsl.control import ControllerGains, ControllerKind
from vsl.experiment import MotionSetup
from vsl.params import RigParams
from vsl.safety import G_PAPER, hic
from vsl.sim import CHANNELS, Imperfections, MotionExperiment
from vsl.stepper import MotionStepper, SpeedSupervisor

IMPACT_CHANNELS: tuple[str, ...] = tuple(ik.IMPACT_RECORD.names or ())
"""Recorded channels of :class:`ImpactResult` (columns of ``data``)."""
DAQ_RATE_HZ = 20_000.0


@dataclass(frozen=True)
class ImpactExperiment:
    """An impact test; ``ImpactExperiment()`` is the paper's VSL, rigid, VC = 1 rad/s case."""

    link_mode: Literal["VSL", "CSL"] = "VSL"
    covering: Literal["rigid", "foam"] = "rigid"
    impact_speed_m_s: float = 0.31
    """Planned tip speed at contact [m/s]; VC = speed / tip radius (0.31 m/s ↔ 1 rad/s)."""
    controller: ControllerKind = "PDESODF"
    gains: ControllerGains = field(default_factory=ControllerGains)
    a_max_rad_s2: float = 1.0
    j_max_rad_s3: float = 1.0
    k_min_n_per_m: float = 140.0
    k_max_n_per_m: float = 3900.0
    force_threshold_n: float = 5.0
    """Contact force above which the motor torque is cut [N] (§4.3)."""
    detection_delay_s: float = 0.001
    """From the force crossing the threshold to the torque cut [s]. Assumption: force channel
    and control loop read every 0.5 ms plus the drive's response; the paper gives none."""
    contact_cut_s: float = 0.01
    """The rig's fallback: the torque is cut this long after the first contact whatever the
    force [s]. Assumption: 2× the paper's ≈ 4 ms first contact phase plus its 1 ms delay; the
    four impact tests of §4.3 cut at their 5 N threshold within 5 ms."""
    contact_cut_rad: float = 0.02
    """The rig's fallback: the torque is cut once the hub is this far past the contact angle
    θ_h [rad] (6 mm of tip travel at the paper's 0.31 m radius)."""
    head: HeadParams = field(default_factory=HeadParams)
    contact: ContactLaw | None = None
    """The contact law; ``None`` takes ``CONTACTS[covering]``."""
    record_s: float = 0.25
    """Time recorded after the planned contact [s]."""
    pre_contact_s: float = 0.01
    """Time recorded before the planned contact [s]."""
    plant_rate_hz: float = 80_000.0
    """RK4 rate of arm, contact and head during the impact [Hz] (a multiple of 20 kHz)."""
    imperfections: Imperfections = field(default_factory=Imperfections)
    seed: int = 0

    def __post_init__(self) -> None:
        if self.link_mode not in ("VSL", "CSL"):
            raise InvalidParameter(
                "link_mode", f"link_mode must be 'VSL' or 'CSL', got {self.link_mode!r}")
        if self.covering not in CONTACTS:
            raise InvalidParameter(
                "covering", f"covering must be one of {sorted(CONTACTS)}, got {self.covering!r}")
        check_in_range("impact_speed_m_s", self.impact_speed_m_s, 0.0, 5.0, low_open=True)
        for name in ("force_threshold_n", "record_s", "pre_contact_s", "contact_cut_s",
                     "contact_cut_rad"):
            check_positive(name, getattr(self, name))
        check_positive("detection_delay_s", self.detection_delay_s, allow_zero=True)
        check_in_range("plant_rate_hz", self.plant_rate_hz, 20_000.0, 2_000_000.0)
        if round(self.plant_rate_hz / DAQ_RATE_HZ) * DAQ_RATE_HZ != self.plant_rate_hz:
            raise InvalidParameter(
                "plant_rate_hz", f"plant_rate_hz must be a multiple of {DAQ_RATE_HZ:.0f} Hz, "
                             f"got {self.plant_rate_hz}")
        if self.record_s < 0.015:
            raise InvalidParameter(
                "record_s", f"record_s must be ≥ 0.015 s (the HIC15 window), got {self.record_s}")
        # the motion part validates the rest (controller, limits, stiffness range, seed)
        self.motion_experiment(RigParams())

    @property
    def contact_law(self) -> ContactLaw:
        return CONTACTS[self.covering] if self.contact is None else self.contact

    def motion_experiment(self, params: RigParams) -> MotionExperiment:
        """The approach move: a cruise at VC of at least 1 s, centred on the head."""
        vc = self.impact_speed_m_s / params.total_length_m
        exp = MotionExperiment(
            controller=self.controller, target_angle_rad=1.0, v_max_rad_s=vc,
            a_max_rad_s2=self.a_max_rad_s2, j_max_rad_s3=self.j_max_rad_s3, gains=self.gains,
            stiffness_mode="scheduled" if self.link_mode == "VSL" else "constant",
            k_min_n_per_m=self.k_min_n_per_m, k_max_n_per_m=self.k_max_n_per_m,
            k_constant_n_per_m=self.k_max_n_per_m, settle_s=0.0,
            imperfections=self.imperfections, seed=self.seed,
        )
        ramp = vc / self.a_max_rad_s2 + self.a_max_rad_s2 / self.j_max_rad_s3
        ramp = max(ramp, 2 * math.sqrt(vc / self.j_max_rad_s3))
        return replace(exp, target_angle_rad=vc * (ramp + 1.0))


@dataclass(frozen=True)
class ImpactMetrics:
    """Summary of an impact run (times relative to the first contact)."""

    hic15: float
    """HIC15 of the head acceleration over the record [-]."""
    hic15_first_phase: float
    """HIC15 of the head acceleration within the first contact phase only [-]."""
    peak_force_n: float
    peak_head_accel_g: float
    impact_speed_m_s: float
    """Measured tip speed at the first contact [m/s]."""
    k_link_n_per_m: float
    """Link stiffness at contact [N/m]."""
    phases_s: tuple[tuple[float, float], ...]
    """Contact phases (start, end) [s] after the first contact."""
    torque_cut_s: float | None
    """When the motor torque was cut [s], or None if nothing cut it."""
    torque_cut_by: Literal["force_threshold", "contact_time", "contact_angle"] | None = None
    """What cut the torque: the force threshold (the paper's), or one of the rig's fallback
    bounds (``contact_cut_s``, ``contact_cut_rad``); None if nothing did."""

    @property
    def first_phase_duration_s(self) -> float:
        return self.phases_s[0][1] - self.phases_s[0][0] if self.phases_s else 0.0


@dataclass(frozen=True)
class ImpactResult:
    """Samples at the DAQ rate around the impact, and the metrics."""

    experiment: ImpactExperiment
    sample_rate_hz: float
    t0_s: float
    """Time of the first sample on the move's clock [s]."""
    contact_time_s: float
    """Time of the first contact on the move's clock [s] (NaN if none)."""
    data: NDArray[np.float32]
    metrics: ImpactMetrics

    @property
    def t(self) -> NDArray[np.float64]:
        """Sample times relative to the first contact [s]."""
        base = self.contact_time_s if math.isfinite(self.contact_time_s) else self.t0_s
        return self.t0_s - base + np.arange(self.data.shape[0]) / self.sample_rate_hz

    @property
    def head_accel_g(self) -> NDArray[np.float64]:
        """Resultant head acceleration in g (g = 9.8 m/s², as the paper)."""
        return np.abs(np.asarray(self.head_accel_m_s2, dtype=np.float64)) / G_PAPER

    def __getattr__(self, name: str) -> NDArray[np.float32]:
        if name in IMPACT_CHANNELS:
            return self.data[:, IMPACT_CHANNELS.index(name)]
        raise AttributeError(name)


def head_config(exp: ImpactExperiment, params: RigParams, theta_h: float) -> ik.HeadConfig:
    """The contact, head and cut-off of an impact as the compiled loop reads them."""
    law, head = exp.contact_law, exp.head
    return ik.HeadConfig(
        theta_rad=theta_h,
        c_m=params.payload_radius_m + (1 - params.prb_gamma) * params.flexible_length_m,
        d_m=params.prb_gamma * params.flexible_length_m,
        stiffness=law.stiffness, exponent=law.exponent,
        damping_factor_s_per_m=law.damping_factor(exp.impact_speed_m_s),
        mass_kg=head.mass_kg, neck_stiffness_n_per_m=head.translational_stiffness_n_per_m,
        neck_damping_n_s_per_m=head.damping_n_s_per_m,
        force_threshold_n=exp.force_threshold_n, detection_delay_s=exp.detection_delay_s,
        record_every=round(exp.plant_rate_hz / DAQ_RATE_HZ), contact_cut_s=exp.contact_cut_s,
        contact_cut_rad=exp.contact_cut_rad)


class ApproachTripped(RuntimeError):
    """The speed supervisor stopped an impact test's approach before the contact."""

    def __init__(self, t_s: float, speed_rad_s: float, trip_rad_s: float) -> None:
        super().__init__(f"the approach reached {speed_rad_s:.4f} rad/s at t = {t_s:.3f} s, "
                         f"above the trip speed {trip_rad_s:.4f} rad/s")
        self.t_s, self.speed_rad_s, self.trip_rad_s = t_s, speed_rad_s, trip_rad_s


@dataclass(frozen=True)
class Approach:
    """An impact test's approach move, run by the compiled motion loop up to ``pre_contact_s``
    before the planned contact, where the impact loop takes over (:func:`impact_after`).

    The states at the hand-over are copies: one approach serves every impact of the same move
    (another force threshold, say), and its ``stepper`` may go on along the move meanwhile."""

    motion: MotionExperiment
    """The approach move (``ImpactExperiment.motion_experiment(params)``)."""
    params: RigParams
    """The plant it ran on (and the controller's model)."""
    setup: MotionSetup
    stepper: MotionStepper
    """The move's stepper, at cycle ``i_pre`` when the approach is made."""
    i_pre: int
    """Control cycles run before the hand-over."""
    before: NDArray[np.float64]
    """Their samples (columns ``sim.CHANNELS``)."""
    plant_state: NDArray[np.void]
    """The plant at the hand-over (a copy)."""
    controller_state: NDArray[np.void]
    """The controller's memory at the hand-over (a copy)."""


def _hand_over_cycle(exp: ImpactExperiment, setup: MotionSetup, rate_hz: float) -> int:
    """The control cycle at which the impact loop takes over: ``pre_contact_s`` before the
    head, which stands half-way through the planned move."""
    t_head = 0.5 * setup.trajectory.duration_s
    return math.floor((t_head - exp.pre_contact_s) * rate_hz)


def run_approach(experiment: ImpactExperiment, params: RigParams | None = None,
                 trip_speed_rad_s: float | None = None) -> Approach:
    """Run ``experiment``'s approach on ``params`` up to the hand-over to the impact loop;
    with ``trip_speed_rad_s`` supervised as in :func:`simulate_impact`."""
    params = RigParams() if params is None else params
    motion = experiment.motion_experiment(params)
    supervisor = SpeedSupervisor(trip_speed_rad_s) if trip_speed_rad_s else None
    stepper = MotionStepper(motion, params, supervisor)
    setup = stepper.setup
    i_pre = _hand_over_cycle(experiment, setup, motion.control_rate_hz)
    before = stepper.step(i_pre)  # the compiled motion loop up to just before the contact
    if stepper.trip is not None:
        trip = stepper.trip
        raise ApproachTripped(trip.t_s, trip.speed_rad_s, trip.trip_rad_s)
    return Approach(motion, params, setup, stepper, i_pre, before,
                    stepper.plant_state.copy(), stepper.controller_state.copy())


def impact_after(approach: Approach, experiment: ImpactExperiment) -> ImpactResult:
    """``experiment``'s impact from ``approach``, which must be its own approach (the same
    move on the same rig, handed over at the same cycle): everything but the contact, the head
    and the torque cut-off must equal what the approach was run for."""
    exp, params, setup = experiment, approach.params, approach.setup
    rate = approach.motion.control_rate_hz
    i_pre = approach.i_pre
    if exp.motion_experiment(params) != approach.motion or \
            _hand_over_cycle(exp, setup, rate) != i_pre:
        raise InvalidParameter("approach", "the approach was run for another move or "
                               "pre_contact_s than this impact's")
    dt = 1.0 / rate
    t_head = 0.5 * setup.trajectory.duration_s
    n_impact = min(math.ceil((exp.pre_contact_s + exp.record_s) * rate),
                   setup.reference.shape[0] - i_pre)
    theta_h = float(setup.trajectory.sample(np.array(t_head))[0])
    hc = head_config(exp, params, theta_h)
    n_sub = round(exp.plant_rate_hz / rate)
    out = np.zeros(n_impact * round(DAQ_RATE_HZ / rate), dtype=ik.IMPACT_RECORD)
    t0 = i_pre * dt
    t_cut, cut_by = ik.run_impact(setup.plant_config, hc, setup.controller_config,
                                  approach.controller_state.copy(), approach.plant_state.copy(),
                                  setup.reference[i_pre:i_pre + n_impact],
                                  setup.gauge_noise_m[i_pre:i_pre + n_impact], n_sub, t0, out)
    k_link = (float(approach.before[-1, CHANNELS.index("k_link_n_per_m")]) if i_pre > 0
              else float("nan"))
    return _result(exp, as_columns(out), t0, t_cut, int(cut_by), k_link)


def simulate_impact(experiment: ImpactExperiment | None = None,
                    params: RigParams | None = None,
                    trip_speed_rad_s: float | None = None) -> ImpactResult:
    """Simulate one impact test on the rig ``params`` (default: the paper's).

    With ``trip_speed_rad_s`` the approach is supervised as in :mod:`vsl.stepper`: a hub or
    tip angular speed above it before the contact raises :class:`ApproachTripped` (the rig
    stops the arm instead of striking the head).
    """
    exp = ImpactExperiment() if experiment is None else experiment
    return impact_after(run_approach(exp, params, trip_speed_rad_s), exp)


def _result(exp: ImpactExperiment, out: NDArray[np.float64], t0: float, t_cut: float,
            cut_by: int, k_link: float) -> ImpactResult:
    if not np.all(np.isfinite(out)):
        raise FloatingPointError("the impact simulation diverged; raise plant_rate_hz")
    fs = DAQ_RATE_HZ
    force = out[:, IMPACT_CHANNELS.index("contact_force_n")]
    accel_g = np.abs(out[:, IMPACT_CHANNELS.index("head_accel_m_s2")]) / G_PAPER
    phases = contact_phases(force, fs)
    touched = np.flatnonzero(force > 0)
    i0 = int(touched[0]) if touched.size else 0
    contact_t = t0 + i0 / fs if touched.size else float("nan")
    first = np.zeros_like(accel_g)
    if phases:
        a, b = phases[0]
        first[a:b + 1] = accel_g[a:b + 1]
    metrics = ImpactMetrics(
        hic15=hic(accel_g, fs).value,
        hic15_first_phase=hic(first, fs).value,
        peak_force_n=float(np.max(force)),
        peak_head_accel_g=float(np.max(accel_g)),
        impact_speed_m_s=(float(out[i0, IMPACT_CHANNELS.index("tip_speed_m_s")])
                          if touched.size else 0.0),
        k_link_n_per_m=k_link,
        phases_s=tuple(((a - i0) / fs, (b - i0) / fs) for a, b in phases),
        torque_cut_s=(t_cut - contact_t) if t_cut >= 0 and touched.size else None,
        torque_cut_by=ik.CUT_BY[cut_by - 1] if t_cut >= 0 and cut_by else None,  # type: ignore[arg-type]
    )
    return ImpactResult(exp, fs, t0, contact_t, out.astype(np.float32), metrics)


def _simulate_pair(args: tuple[ImpactExperiment, RigParams]) -> ImpactResult:
    return simulate_impact(*args)


def _simulate_metrics(args: tuple[ImpactExperiment, RigParams]) -> ImpactMetrics:
    return simulate_impact(*args).metrics


@overload
def simulate_impacts(experiments: Sequence[ImpactExperiment], *, params: RigParams | None = ...,
                     workers: int | None = ..., executor: Executor | None = ...,
                     metrics_only: Literal[False] = ...) -> list[ImpactResult]: ...
@overload
def simulate_impacts(experiments: Sequence[ImpactExperiment], *, params: RigParams | None = ...,
                     workers: int | None = ..., executor: Executor | None = ...,
                     metrics_only: Literal[True]) -> list[ImpactMetrics]: ...
def simulate_impacts(experiments: Sequence[ImpactExperiment], *,
                     params: RigParams | None = None, workers: int | None = None,
                     executor: Executor | None = None,
                     metrics_only: bool = False) -> list[ImpactResult] | list[ImpactMetrics]:
    """Simulate many impact tests in parallel; results keep the order. The options are those
    of :func:`vsl.sim.simulate_many` (local processes, any Executor such as a Dask cluster's,
    metrics without the samples)."""
    params = RigParams() if params is None else params
    exps = list(experiments)
    for i, e in enumerate(exps):
        if not isinstance(e, ImpactExperiment):
            raise InvalidParameter("experiments", f"experiments[{i}] must be an ImpactExperiment, "
                             f"got {type(e).__name__}")
    fn: Callable[[tuple[ImpactExperiment, RigParams]], Any] = (
        _simulate_metrics if metrics_only else _simulate_pair)
    return parallel_map(fn, [(e, params) for e in exps], workers, executor)
