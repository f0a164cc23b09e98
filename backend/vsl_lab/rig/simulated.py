"""The simulated rig: the core's motion and impact simulations, streamed in chunks.

A motion run advances the compiled closed loop one chunk at a time, so samples reach storage
while it runs, it can be paced in real time, and an abort replaces the rest of the reference
with a time-optimal jerk-limited stop (``vsl.replanning.plan_stop``). An e-stop cuts the run at
the next chunk and holds the rig until reset.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from vsl.experiment import MotionExperiment, gauge_noise
from vsl.impact import IMPACT_CHANNELS, ApproachTripped, ImpactExperiment, simulate_impact
from vsl.params import RigParams
from vsl.safety import hic
from vsl.sensors import SensorNoise, measure_samples
from vsl.sim import CHANNELS, motion_metrics
from vsl.stepper import MotionStepper, SpeedSupervisor, SupervisorTrip
from vsl.stiffness import link_stiffness_from_pressure, pressure_from_link_stiffness
from vsl.twin import RigModel
from vsl_lab.rig.base import (
    EstopResult,
    Rig,
    RigLimits,
    RigStatus,
    RunOutcome,
    RunSink,
    SpeedLimit,
)
from vsl_lab.specs import ImpactSpec, MotionSpec, to_core

CH_Q1, CH_TIP, CH_K_LINK, CH_PRESSURE = (CHANNELS.index(c) for c in (
    "q1_rad", "tip_deflection_m", "k_link_n_per_m", "pressure_pa"))


class SimulatedRig(Rig):
    """The paper's rig in simulation (``RigParams()`` unless given), or the rig of a model.

    ``model`` (a :class:`vsl.twin.RigModel`, or a callable returning the current one, e.g. the
    active calibration's) replaces the plant: its parameters and plant imperfections, and its
    sensors' noise on what is recorded. The controller stays built on ``params`` (the nominal
    rig), as a real rig's controller is built on the model it was given.
    """

    def __init__(self, params: RigParams | None = None, chunk_seconds: float = 0.25,
                 realtime_speed: float = 1.0, realtime_block_s: float = 1 / 120,
                 model: RigModel | Callable[[], RigModel | None] | None = None) -> None:
        self.params = RigParams() if params is None else params
        self.model = model
        self._pinned: tuple[RigModel | None] | None = None
        self.limits = RigLimits(self.params.k_link_min_n_per_m, self.params.k_link_max_n_per_m)
        self.chunk_seconds = chunk_seconds
        self.realtime_speed = realtime_speed
        self.realtime_block_s = realtime_block_s
        """Block length when paced in real time [s]: small, so that watchers see it move."""
        self._estop = threading.Event()
        self._busy = False
        self._k: float | None = self.params.k_link_max_n_per_m
        self._p: float | None = None

    def status(self) -> RigStatus:
        return RigStatus(mode="sim", connected=True, busy=self._busy,
                         estopped=self._estop.is_set(), k_link_n_per_m=self._k,
                         pressure_pa=self._p)

    def estop(self, timeout_s: float = 0.5) -> EstopResult:
        self._estop.set()
        return EstopResult(True, "the simulated rig stopped (torque off)")

    def set_rest_stiffness(self, k_link_n_per_m: float) -> None:
        """The link stiffness reported at rest [N/m] (the bridge's ``configure``)."""
        self._k = float(k_link_n_per_m)

    def reset(self) -> None:
        self._estop.clear()

    def run(self, spec: MotionSpec | ImpactSpec, sink: RunSink,
            should_abort: Callable[[], bool], speed_limit: SpeedLimit | None) -> RunOutcome:
        if speed_limit is None:
            return RunOutcome("failed", error="no speed limit was given; the rig does not "
                                              "start without one")
        if self._estop.is_set():
            return RunOutcome("failed", error="the rig is e-stopped; reset it first")
        self._busy = True
        try:
            exp = to_core(spec)
            if isinstance(exp, MotionExperiment):
                return self._run_motion(exp, spec.realtime, sink, should_abort, speed_limit)
            return self._run_impact(exp, spec.realtime, sink, should_abort, speed_limit)
        finally:
            self._busy = False

    def current_model(self) -> RigModel | None:
        """The model the next run simulates (None: ``params`` and each run's imperfections)."""
        if self._pinned is not None:
            return self._pinned[0]
        return self.model() if callable(self.model) else self.model

    def pin_model(self, model: RigModel | None, pinned: bool = True) -> None:
        """Run the next runs on ``model`` (None: the nominal plant) whatever ``self.model``
        says, until unpinned (``pinned=False``): the worker pins the model it checked a run
        with, so that the run records the model it ran on."""
        self._pinned = (model,) if pinned else None

    # -- motion ------------------------------------------------------------------------
    def _run_motion(self, exp: MotionExperiment, realtime: bool, sink: RunSink,
                    should_abort: Callable[[], bool], limit: SpeedLimit) -> RunOutcome:
        model = self.current_model()
        plant = self.params if model is None else model.params
        if model is not None:
            exp = model.apply(exp)
        stepper = MotionStepper(exp, plant, SpeedSupervisor(limit.trip_rad_s),
                                controller_params=self.params)
        sensors = _Sensors(model.sensors, exp, stepper.planned_samples) \
            if model is not None and model.sensors is not None else None
        rate = stepper.sample_rate_hz
        sink.begin(CHANNELS, rate, stepper.planned_samples)
        pacer = _Pacer(realtime, self.realtime_speed)
        block_s = self.realtime_block_s * self.realtime_speed if realtime else self.chunk_seconds
        chunk = max(1, round(block_s * rate))
        recorded: list[np.ndarray] = []
        aborted = False
        while not stepper.finished:
            if self._estop.is_set():
                return self._motion_outcome(recorded, stepper, limit, "aborted",
                                            "e-stop: torque off")
            if should_abort() and not aborted:
                aborted = True
                stepper.stop()
                sink.progress(1.0, {"stopping": 1.0})
            tripped = stepper.trip is not None
            out = stepper.step(chunk)
            if sensors is not None:
                out = sensors.measure(out, stepper.stopping)
            recorded.append(out)
            sink.write(out.astype(np.float32))
            self._k, self._p = float(out[-1, CH_K_LINK]), float(out[-1, CH_PRESSURE])
            if stepper.trip is not None and not tripped:
                sink.progress(1.0, {"stopping": 1.0})
            elif not aborted and stepper.trip is None:
                sink.progress(stepper.samples_done / stepper.planned_samples, {
                    "t_s": stepper.t_s, "q1_rad": float(out[-1, CH_Q1]),
                    "tip_deflection_mm": float(out[-1, CH_TIP]) * 1e3,
                    "k_link_n_per_m": self._k})
            pacer.wait(stepper.t_s)
        if stepper.trip is not None:
            return self._motion_outcome(recorded, stepper, limit, "failed",
                                        _trip_message(stepper.trip, limit))
        if aborted:
            return self._motion_outcome(recorded, stepper, limit, "aborted",
                                        "aborted: stopped with a jerk-limited stop")
        return self._motion_outcome(recorded, stepper, limit, "completed", None)

    @staticmethod
    def _motion_outcome(recorded: list[np.ndarray], stepper: MotionStepper, limit: SpeedLimit,
                        status: str, error: str | None) -> RunOutcome:
        if not recorded:
            return RunOutcome(status, {}, error)
        samples = np.concatenate(recorded)
        if not np.all(np.isfinite(samples)):
            return RunOutcome("failed", {}, "the simulation diverged (non-finite state)")
        m = motion_metrics(samples, stepper.trajectory)
        metrics: dict[str, Any] = {
            "tracking_error_max_rad": m.tracking_error_max_rad,
            "tracking_error_rms_rad": m.tracking_error_rms_rad,
            "tip_deflection_rms_mm": m.tip_deflection_rms_mm,
            "peak_speed_rad_s": m.peak_speed_rad_s,
            "peak_torque_nm": m.peak_torque_nm,
            "duration_s": m.planned_duration_s,
            "extra": {"final_error_rad": m.final_error_rad,
                      "tip_deflection_max_mm": m.tip_deflection_max_mm,
                      "speed_limit_rad_s": limit.hub_rad_s,
                      "speed_trip_rad_s": limit.trip_rad_s},
        }
        if stepper.trip is not None:
            metrics["extra"]["supervisor"] = {
                "t_s": stepper.trip.t_s, "hub_speed_rad_s": stepper.trip.hub_speed_rad_s,
                "tip_speed_rad_s": stepper.trip.tip_speed_rad_s,
                "torque_off_t_s": stepper.trip.torque_off_t_s}
        return RunOutcome(status, metrics, error)

    # -- impact ------------------------------------------------------------------------
    def _run_impact(self, exp: ImpactExperiment, realtime: bool, sink: RunSink,
                    should_abort: Callable[[], bool], limit: SpeedLimit) -> RunOutcome:
        if should_abort():
            return RunOutcome("aborted", {}, "aborted before the impact")
        model = self.current_model()
        try:
            result = simulate_impact(exp, self.params if model is None else model.params,
                                     trip_speed_rad_s=limit.trip_rad_s)
        except ApproachTripped as trip:
            return RunOutcome("failed", {"peak_speed_rad_s": trip.speed_rad_s}, (
                f"speed supervisor: the approach reached {trip.speed_rad_s:.4f} rad/s at "
                f"t = {trip.t_s:.3f} s, above the limit {limit.hub_rad_s:.4f} rad/s + "
                f"{100 * limit.margin:g} % (trip at {limit.trip_rad_s:.4f} rad/s); the arm "
                "was stopped before the contact"))
        fs = result.sample_rate_hz
        sink.begin(IMPACT_CHANNELS, fs, result.data.shape[0])
        pacer = _Pacer(realtime, self.realtime_speed)
        block_s = self.realtime_block_s * self.realtime_speed if realtime else self.chunk_seconds
        chunk = max(1, round(block_s * fs))
        for start in range(0, result.data.shape[0], chunk):
            if self._estop.is_set():
                return RunOutcome("aborted", {}, "e-stop: torque off")
            block = result.data[start:start + chunk]
            sink.write(block)
            sink.progress((start + block.shape[0]) / result.data.shape[0],
                          {"contact_force_n": float(np.max(block[:, 0]))})
            pacer.wait((start + block.shape[0]) / fs)
        m = result.metrics
        self._k = m.k_link_n_per_m
        k_lo = float(link_stiffness_from_pressure(0.0))
        k_hi = float(link_stiffness_from_pressure(self.params.pressure_max_pa))
        self._p = float(pressure_from_link_stiffness(min(max(self._k, k_lo), k_hi),
                                                     self.params.pressure_max_pa))
        window = hic(result.head_accel_g, fs)
        before = result.t < 0.0  # the record's approach, before the first contact
        hub = np.abs(np.asarray(result.q1_dot_rad_s, dtype=np.float64))
        return RunOutcome("completed", {
            "hic15": m.hic15, "hic15_first_phase": m.hic15_first_phase,
            "peak_force_n": m.peak_force_n, "peak_head_accel_g": m.peak_head_accel_g,
            "duration_s": float(result.data.shape[0] / fs),
            # over the whole record, the rebound after the contact included (the torque is
            # cut at the force threshold: that speed is the collision's, not the motor's)
            "peak_speed_rad_s": float(np.max(hub)),
            "extra": {"impact_speed_measured_m_s": m.impact_speed_m_s,
                      "approach_peak_speed_rad_s": (float(np.max(hub[before]))
                                                    if np.any(before) else None),
                      "speed_limit_rad_s": limit.hub_rad_s,
                      "peak_tip_speed_m_s": float(np.max(np.abs(np.asarray(
                          result.tip_speed_m_s, dtype=np.float64)))),
                      "k_link_n_per_m": m.k_link_n_per_m,
                      "phases_s": [list(p) for p in m.phases_s],
                      "first_phase_duration_s": m.first_phase_duration_s,
                      "torque_cut_s": m.torque_cut_s,
                      "torque_cut_by": m.torque_cut_by,
                      "t0_s": float(result.t[0]),
                      "hic_window_s": [window.t1_s + float(result.t[0]),
                                       window.t2_s + float(result.t[0])]},
        })


class _Sensors:
    """What a modelled rig's sensors record of the plant's samples, chunk by chunk: the
    encoder's steps, velocity and torque noise, and on the tip the gauge noise its controller
    read (``vsl.sensors``)."""

    def __init__(self, noise: SensorNoise, exp: MotionExperiment, planned: int) -> None:
        self.noise = noise
        self.gauges = gauge_noise(exp, planned)
        self.rng = np.random.default_rng(exp.seed + 1)
        self.i = 0

    def measure(self, out: np.ndarray, stopping: bool) -> np.ndarray:
        n = out.shape[0]
        gauge = self.gauges[self.i:self.i + n] if not stopping else np.zeros(0)
        gauge = np.concatenate([gauge, np.zeros(n - gauge.shape[0])])
        self.i += n
        return measure_samples(out, self.noise, self.rng, gauge)


def _trip_message(trip: SupervisorTrip, limit: SpeedLimit) -> str:
    action = ("then the torque was cut at t = "
              f"{trip.torque_off_t_s:.3f} s because the arm did not slow down"
              if trip.torque_off_t_s is not None else "the arm came to rest")
    return (f"speed supervisor: measured hub speed {abs(trip.hub_speed_rad_s):.4f} rad/s and "
            f"tip speed {abs(trip.tip_speed_rad_s):.4f} rad/s at t = {trip.t_s:.3f} s; the "
            f"limit is {limit.hub_rad_s:.4f} rad/s + {100 * limit.margin:g} % (trip at "
            f"{limit.trip_rad_s:.4f} rad/s). Stopped with a jerk-limited stop; {action}")


class _Pacer:
    """Sleeps so that simulated time advances with the wall clock (× speed) when enabled."""

    def __init__(self, enabled: bool, speed: float) -> None:
        self.enabled, self.speed, self.start = enabled, speed, time.monotonic()

    def wait(self, sim_seconds: float) -> None:
        if self.enabled:
            delay = self.start + sim_seconds / self.speed - time.monotonic()
            if delay > 0:
                time.sleep(delay)
