"""The simulated rig: the core's motion and impact simulations, streamed in chunks.

A motion run advances the compiled closed loop one chunk at a time, so samples reach storage
while it runs, it can be paced in real time, and an abort replaces the rest of the reference
with a time-optimal jerk-limited stop (``vsl.replanning.plan_stop``). An e-stop cuts the run at
the next chunk and holds the rig until reset.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np

from vsl import _sim_kernel as sk
from vsl.control import STATE_SIZE
from vsl.impact import IMPACT_CHANNELS, ImpactExperiment, simulate_impact
from vsl.params import RigParams
from vsl.planning import Trajectory
from vsl.replanning import plan_stop
from vsl.safety import hic
from vsl.sim import CHANNELS, MotionExperiment, motion_metrics, prepare_motion, pressure_schedule
from vsl.stiffness import link_stiffness_from_pressure, pressure_from_link_stiffness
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


class SimulatedRig(Rig):
    """The paper's rig in simulation (``RigParams()`` unless given)."""

    def __init__(self, params: RigParams | None = None, chunk_seconds: float = 0.25,
                 realtime_speed: float = 1.0, realtime_block_s: float = 1 / 120) -> None:
        self.params = RigParams() if params is None else params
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
                return self._run_motion(exp, spec.realtime, sink, should_abort)
            return self._run_impact(exp, spec.realtime, sink, should_abort)
        finally:
            self._busy = False

    # -- motion ------------------------------------------------------------------------
    def _run_motion(self, exp: MotionExperiment, realtime: bool, sink: RunSink,
                    should_abort: Callable[[], bool]) -> RunOutcome:
        setup = prepare_motion(exp, self.params)
        rate = exp.control_rate_hz
        ref, p_cmd, noise = setup.reference, setup.pressure_command_pa, setup.gauge_noise_m
        sink.begin(CHANNELS, rate, ref.shape[0])
        pacer = _Pacer(realtime, self.realtime_speed)
        x, st = setup.initial_state.copy(), np.zeros(STATE_SIZE)
        block_s = self.realtime_block_s * self.realtime_speed if realtime else self.chunk_seconds
        chunk = max(1, round(block_s * rate))
        recorded: list[np.ndarray] = []
        done, aborted = 0, False
        while done < ref.shape[0]:
            if self._estop.is_set():
                return self._motion_outcome(recorded, setup.trajectory, "aborted",
                                            "e-stop: torque off")
            if should_abort() and not aborted:
                aborted = True
                ref, p_cmd, noise = self._stop_reference(exp, ref[done], rate)
                done = 0
                sink.progress(1.0, {"stopping": 1.0})
                continue
            end = min(done + chunk, ref.shape[0])
            out = np.empty((end - done, sk.N_CHANNELS))
            sk.run_motion(setup.plant_config, setup.controller_config, st, x, ref[done:end],
                          p_cmd[done:end], noise[done:end], out)
            recorded.append(out)
            sink.write(out.astype(np.float32))
            self._k, self._p = float(out[-1, sk.CH_K_LINK]), float(out[-1, sk.CH_PRESSURE])
            if not aborted:
                sink.progress(end / ref.shape[0], {
                    "t_s": sum(len(r) for r in recorded) / rate,
                    "q1_rad": float(out[-1, sk.CH_Q1]),
                    "tip_deflection_mm": float(out[-1, sk.CH_TIP]) * 1e3,
                    "k_link_n_per_m": self._k})
            pacer.wait(sum(len(r) for r in recorded) / rate)
            done = end
        if aborted:
            return self._motion_outcome(recorded, setup.trajectory, "aborted",
                                        "aborted: stopped with a jerk-limited stop")
        return self._motion_outcome(recorded, setup.trajectory, "completed", None)

    def _stop_reference(self, exp: MotionExperiment, state: np.ndarray,
                        rate: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        stop = plan_stop(float(state[0]), float(state[1]), float(state[2]), exp.v_max_rad_s,
                         exp.a_max_rad_s2, exp.j_max_rad_s3)
        n = math.ceil((stop.duration_s + 0.2) * rate) + 1
        pos, vel, acc, _ = stop.sample(np.arange(n) / rate)
        ref = np.ascontiguousarray(np.stack([pos, vel, acc], axis=1))
        p_cmd = pressure_schedule(vel, replace(exp, v_max_rad_s=max(exp.v_max_rad_s, 1e-9)),
                                  self.params)
        return ref, p_cmd, np.zeros(n)

    @staticmethod
    def _motion_outcome(recorded: list[np.ndarray], traj: Trajectory, status: str,
                        error: str | None) -> RunOutcome:
        if not recorded:
            return RunOutcome(status, {}, error)
        samples = np.concatenate(recorded)
        if not np.all(np.isfinite(samples)):
            return RunOutcome("failed", {}, "the simulation diverged (non-finite state)")
        m = motion_metrics(samples, traj)
        metrics: dict[str, Any] = {
            "tracking_error_max_rad": m.tracking_error_max_rad,
            "tracking_error_rms_rad": m.tracking_error_rms_rad,
            "tip_deflection_rms_mm": m.tip_deflection_rms_mm,
            "peak_speed_rad_s": m.peak_speed_rad_s,
            "peak_torque_nm": m.peak_torque_nm,
            "duration_s": m.planned_duration_s,
            "extra": {"final_error_rad": m.final_error_rad,
                      "tip_deflection_max_mm": m.tip_deflection_max_mm},
        }
        return RunOutcome(status, metrics, error)

    # -- impact ------------------------------------------------------------------------
    def _run_impact(self, exp: ImpactExperiment, realtime: bool, sink: RunSink,
                    should_abort: Callable[[], bool]) -> RunOutcome:
        if should_abort():
            return RunOutcome("aborted", {}, "aborted before the impact")
        result = simulate_impact(exp, self.params)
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
        return RunOutcome("completed", {
            "hic15": m.hic15, "hic15_first_phase": m.hic15_first_phase,
            "peak_force_n": m.peak_force_n, "peak_head_accel_g": m.peak_head_accel_g,
            "duration_s": float(result.data.shape[0] / fs),
            "extra": {"impact_speed_measured_m_s": m.impact_speed_m_s,
                      "k_link_n_per_m": m.k_link_n_per_m,
                      "phases_s": [list(p) for p in m.phases_s],
                      "first_phase_duration_s": m.first_phase_duration_s,
                      "torque_cut_s": m.torque_cut_s,
                      "t0_s": float(result.t[0]),
                      "hic_window_s": [window.t1_s + float(result.t[0]),
                                       window.t2_s + float(result.t[0])]},
        })


class _Pacer:
    """Sleeps so that simulated time advances with the wall clock (× speed) when enabled."""

    def __init__(self, enabled: bool, speed: float) -> None:
        self.enabled, self.speed, self.start = enabled, speed, time.monotonic()

    def wait(self, sim_seconds: float) -> None:
        if self.enabled:
            delay = self.start + sim_seconds / self.speed - time.monotonic()
            if delay > 0:
                time.sleep(delay)
