"""The motion test's closed loop advanced a chunk at a time, with a stop and a speed supervisor.

:class:`MotionStepper` is the one public way to run the compiled loop step by step: the
simulated rig and the rig emulator stream its chunks, and :func:`vsl.sim.simulate_motion` runs
it to the end in one call. Between chunks the run can be stopped with a time-optimal
jerk-limited stop (``vsl.replanning.plan_stop``) from the reference's current state.

The **speed supervisor** (beyond the paper; the rig side of the HIC-derived limit of eq. 62)
watches, before every control cycle, the hub speed |q̇1| and the tip's angular speed about the
hub |q̇1 + δ̇_t / r| (r the joint-to-payload length, δ_t = γL tan q2 as in eq. 17). When either
exceeds the trip speed it

1. replaces the rest of the reference by a jerk-limited stop planned from the *measured* hub
   position and speed (the run's AC and JC; its VC, or the measured speed if higher), and
2. cuts the motor torque if the arm does not slow down: when during the stop the speed exceeds
   ``torque_off_factor`` × the larger of the speed at the trip and the trip speed, or when the
   arm still moves faster than ``rest_fraction`` × the trip speed once the stop's reference has
   ended. With the torque cut the drive only brakes the hub (dynamic braking).

What it can and cannot bound (seeded cases, the paper's gains, payload and hub inertia ±50 %
of the model, friction, model mismatch and AC/JC across the API's ranges): with VC up to the
limit the peak stayed within 12 % of the limit in 60 of 60 cases; with VC up to 1.6 rad/s
(what the submission interlock refuses) within 15 % in 84 of 100, up to 1.3× where a fast
acceleration (AC 10–45 rad/s²) carries the arm to the torque-cut threshold, and up to 2.0× where
a cut releases a wound link. An *unstable* controller stores more: released, it whipped the hub
to 4.2 rad/s and the tip to 2.6 rad/s in the worst case an attacker found, whatever the drive
does. Hence layer 1 refuses unstable loops and overspeeding plans, and a real rig needs its
hardware brake: this supervisor is a last line, not a speed controller.

The supervisor reads the simulated plant's velocities (an ideal tachometer and strain-gauge
rate); a real rig supervises its own measured velocities the same way (docs/rig-protocol.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from vsl import _sim_kernel as sk
from vsl._validate import InvalidParameter, check_positive
from vsl.control import new_controller_state
from vsl.experiment import MotionExperiment, prepare_motion, pressure_schedule
from vsl.params import RigParams
from vsl.replanning import plan_stop

FloatArray = NDArray[np.float64]
STOP_SETTLE_S = 0.2
"""Time simulated after a stop's reference has reached rest [s]."""
TORQUE_OFF_COAST_S = 2.0
"""Most time simulated after the torque was cut [s]."""


@dataclass(frozen=True)
class SpeedSupervisor:
    """When the rig stops a run for speed, and when it cuts the torque (see the module doc)."""

    trip_rad_s: float
    """Hub or tip angular speed above which the run is stopped [rad/s]."""
    torque_off_factor: float = 1.1
    """During the stop, a speed above this × max(speed at the trip, trip speed) cuts the
    torque: the arm is speeding up instead of slowing down [-]."""
    rest_fraction: float = 0.05
    """Once the stop's reference is at rest, a speed above this × the trip speed cuts the
    torque: the arm did not come to rest [-]."""
    dynamic_braking: bool = True
    """With the torque cut, the drive brakes the hub, τ = −b q̇1 with b = τ_max / trip speed
    (full torque at the trip speed, saturated above), as a servo drive's dynamic braking does;
    False leaves the hub free. Braking halves the hub's whip when a wound-up link is released
    (7.2 → 4.2 rad/s in the worst case found); the payload's own rebound it cannot remove."""

    def brake_nms_per_rad(self, params: RigParams) -> float:
        """b of the dynamic braking [N·m·s/rad] (0 without it)."""
        return params.motor_torque_limit_nm / self.trip_rad_s if self.dynamic_braking else 0.0

    def __post_init__(self) -> None:
        check_positive("trip_rad_s", self.trip_rad_s)
        if not math.isfinite(self.torque_off_factor) or self.torque_off_factor < 1.0:
            raise InvalidParameter(
                "torque_off_factor", f"torque_off_factor must be ≥ 1, got {self.torque_off_factor}")
        check_positive("rest_fraction", self.rest_fraction)


@dataclass(frozen=True)
class SupervisorTrip:
    """What the speed supervisor saw and did."""

    t_s: float
    """Run time of the trip [s]."""
    hub_speed_rad_s: float
    """|q̇1| at the trip [rad/s]."""
    tip_speed_rad_s: float
    """Tip angular speed about the hub at the trip [rad/s]."""
    trip_rad_s: float
    """The trip speed [rad/s]."""
    torque_off_t_s: float | None = None
    """When the torque was cut [s] (None: the jerk-limited stop brought the arm to rest)."""

    @property
    def speed_rad_s(self) -> float:
        """The larger of the two measured speeds [rad/s]."""
        return max(abs(self.hub_speed_rad_s), abs(self.tip_speed_rad_s))


class MotionStepper:
    """A motion test's closed loop (planner, schedule, controller, imperfect plant), stepped.

    Parameters
    ----------
    experiment : MotionExperiment
    params : RigParams, optional
        The plant (default: the paper's rig).
    supervisor : SpeedSupervisor, optional
        Run-time speed supervision (none by default).
    controller_params : RigParams, optional
        The model the controller is built on, before the experiment's nominal-error factors
        (default: ``params``): a rig whose true parameters differ from its controller's.
    tip_measurement_m : array, optional
        What the strain gauges read at each planned cycle [m], replayed into the controller
        instead of the plant's deflection plus noise (see ``vsl.identify``).

    Examples
    --------
    >>> st = MotionStepper(MotionExperiment(controller="PDESO"))
    >>> while not st.finished:
    ...     rows = st.step(500)          # (≤ 500, len(CHANNELS)) float64 samples
    """

    def __init__(self, experiment: MotionExperiment, params: RigParams | None = None,
                 supervisor: SpeedSupervisor | None = None, *,
                 controller_params: RigParams | None = None,
                 tip_measurement_m: FloatArray | None = None) -> None:
        self.experiment = experiment
        self.params = RigParams() if params is None else params
        self.controller_params = self.params if controller_params is None else controller_params
        self.supervisor = supervisor
        setup = prepare_motion(experiment, self.params, self.controller_params,
                               tip_measurement_m)
        self.setup = setup
        self.trajectory = setup.trajectory
        self.sample_rate_hz = experiment.control_rate_hz
        self.planned_samples = int(setup.reference.shape[0])
        """Samples of the run as planned (a stop changes the count)."""
        self._ref, self._p_cmd = setup.reference, setup.pressure_command_pa
        self._noise = setup.gauge_noise_m
        self._x = sk.new_plant_state(setup.initial_pressure_pa)
        self._ctl = new_controller_state()
        self._trip_rad_s = supervisor.trip_rad_s if supervisor else 0.0
        self._torque_on = True
        self._brake_nms_per_rad = (supervisor.brake_nms_per_rad(self.params)
                                   if supervisor else 0.0)
        self._i = 0  # next row of the current reference
        self.samples_done = 0
        self.stopping = False
        """True once a stop (requested or by the supervisor) replaced the reference."""
        self.trip: SupervisorTrip | None = None
        self._coast_rows = 0

    # -- state ---------------------------------------------------------------------------
    @property
    def finished(self) -> bool:
        """Whether the run has nothing left to simulate."""
        return self._i >= self._ref.shape[0]

    @property
    def torque_on(self) -> bool:
        """Whether the motor applies torque (False once the supervisor cut it)."""
        return self._torque_on

    @property
    def t_s(self) -> float:
        """Run time of the next sample [s]."""
        return self.samples_done / self.sample_rate_hz

    @property
    def plant_state(self) -> NDArray[np.void]:
        """The plant now (a one-element ``_sim_kernel.PLANT_STATE`` array; do not resize)."""
        return self._x

    @property
    def controller_state(self) -> NDArray[np.void]:
        """The controller's memory now (a one-element ``control.CONTROLLER_STATE`` array)."""
        return self._ctl

    def speeds(self) -> tuple[float, float]:
        """The plant's hub speed and tip angular speed now [rad/s]."""
        x = self._x[0]
        gl = self.params.prb_gamma * self.params.flexible_length_m
        tip = sk.tip_angular_speed(gl, self.params.total_length_m, x["q2"], x["qd1"], x["qd2"])
        return float(x["qd1"]), float(tip)

    # -- stepping ------------------------------------------------------------------------
    def step(self, n: int) -> FloatArray:
        """Advance up to ``n`` control cycles; returns their samples (columns ``sim.CHANNELS``).

        Fewer rows come back at the end of the run. A supervisor trip inside the chunk starts
        the stop, and the chunk goes on along it.
        """
        if not isinstance(n, int) or n < 1:
            raise InvalidParameter("n", f"n must be an integer ≥ 1, got {n!r}")
        out = np.empty(min(n, self._ref.shape[0] - self._i), dtype=sk.MOTION_RECORD)
        filled = 0
        while filled < out.shape[0] and not self.finished:
            end = min(self._i + out.shape[0] - filled, self._ref.shape[0])
            sup = sk.Supervision(self._trip_rad_s, self.params.total_length_m, self._torque_on,
                                 self._brake_nms_per_rad)
            done = sk.run_motion(self.setup.plant_config, self.setup.controller_config,
                                 self._ctl, self._x, self._ref[self._i:end],
                                 self._p_cmd[self._i:end], self._noise[self._i:end],
                                 out[filled:filled + end - self._i], sup)
            filled += done
            self._i += done
            self.samples_done += done
            if self._i < end:  # the supervisor tripped before cycle self._i
                self._on_trip()
            if self.finished and self.trip is not None:
                self._after_stop_reference()
        return sk.as_columns(out[:filled])

    def run_to_end(self) -> FloatArray:
        """Every remaining sample in one array."""
        parts = []
        while not self.finished:
            parts.append(self.step(self._ref.shape[0] - self._i))
        if not parts:
            return np.empty((0, len(sk.MOTION_RECORD.names or ())))
        return np.concatenate(parts) if len(parts) > 1 else parts[0]

    def stop(self) -> None:
        """Replace the rest of the reference by a jerk-limited stop from its current state."""
        if self.stopping or self.finished:
            return
        r = self._ref[min(self._i, self._ref.shape[0] - 1)]
        self._begin_stop(float(r["q_rad"]), float(r["qd_rad_s"]), float(r["qdd_rad_s2"]),
                         self.experiment.v_max_rad_s)

    def cut_torque(self) -> None:
        """Motor torque off from the next cycle on (the run goes on coasting)."""
        self._torque_on = False
        self._trip_rad_s = 0.0

    # -- stops ---------------------------------------------------------------------------
    def _begin_stop(self, q: float, qd: float, qdd: float, v_max: float) -> None:
        exp = self.experiment
        stop = plan_stop(q, qd, qdd, max(v_max, abs(qd)), exp.a_max_rad_s2, exp.j_max_rad_s3)
        rate = self.sample_rate_hz
        n = math.ceil((stop.duration_s + STOP_SETTLE_S) * rate) + 1
        pos, vel, acc, _ = stop.sample(np.arange(n) / rate)
        self._ref = sk.new_reference(pos, vel, acc)
        sched = replace(exp, v_max_rad_s=max(exp.v_max_rad_s, 1e-9))
        self._p_cmd = np.asarray(pressure_schedule(vel, sched, self.params))
        self._noise = self._gauges_off(n)
        self._i = 0
        self.stopping = True

    def _gauges_off(self, n: int) -> FloatArray:
        """Noise-free gauges for ``n`` cycles of a stop or hold (a replayed reading ends)."""
        if self.setup.plant_config.gauge_replay:
            self.setup = replace(self.setup, plant_config=self.setup.plant_config._replace(
                gauge_replay=False))
        return np.zeros(n)

    def _on_trip(self) -> None:
        sup = self.supervisor
        assert sup is not None
        hub, tip = self.speeds()
        if self.trip is None:  # first trip: stop from the measured state
            self.trip = SupervisorTrip(self.t_s, hub, tip, sup.trip_rad_s)
            self._trip_rad_s = sup.torque_off_factor * max(self.trip.speed_rad_s, sup.trip_rad_s)
            self._begin_stop(float(self._x[0]["q1"]), hub, 0.0, self.experiment.v_max_rad_s)
        else:  # speeding up during the stop: torque off
            self._torque_off()

    def _after_stop_reference(self) -> None:
        """The stop's reference has ended: cut the torque if the arm still moves."""
        sup = self.supervisor
        assert sup is not None and self.trip is not None
        hub, tip = self.speeds()
        moving = max(abs(hub), abs(tip)) > sup.rest_fraction * sup.trip_rad_s
        if moving and self.torque_on:
            self._torque_off()
        elif moving and self._coast_rows < TORQUE_OFF_COAST_S * self.sample_rate_hz:
            self._extend_hold(0.25)

    def _torque_off(self) -> None:
        assert self.trip is not None
        self.trip = replace(self.trip, torque_off_t_s=self.t_s)
        self.cut_torque()
        self._extend_hold(0.5)

    def _extend_hold(self, seconds: float) -> None:
        """Continue from here for ``seconds`` with a reference resting at the current angle."""
        n = max(1, round(seconds * self.sample_rate_hz))
        q = float(self._x[0]["q1"])
        self._ref = sk.new_reference(np.full(n, q), np.zeros(n), np.zeros(n))
        self._p_cmd = np.full(n, float(self._p_cmd[-1]))
        self._noise = self._gauges_off(n)
        self._i = 0
        self._coast_rows += n



@dataclass(frozen=True)
class PeakSpeeds:
    """Peak speeds of a simulated run [rad/s]."""

    hub_rad_s: float
    """max |q̇1|."""
    tip_rad_s: float
    """max tip angular speed about the hub, |q̇1 + δ̇_t / r|."""
    finite: bool
    """False if the simulation diverged (then both peaks are inf)."""

    @property
    def max_rad_s(self) -> float:
        return max(self.hub_rad_s, self.tip_rad_s)


def peak_speeds(experiment: MotionExperiment, params: RigParams | None = None, *,
                controller_params: RigParams | None = None) -> PeakSpeeds:
    """Simulate ``experiment`` on ``params`` (no supervision; the controller built on
    ``controller_params``, default ``params``) and return its peak speeds
    (:func:`peaks_of`)."""
    params = RigParams() if params is None else params
    data = MotionStepper(experiment, params, controller_params=controller_params).run_to_end()
    return peaks_of(data, experiment.control_rate_hz, params)


def peaks_of(data: FloatArray, rate_hz: float, params: RigParams) -> PeakSpeeds:
    """Peak speeds of the samples ``data`` (columns ``sim.CHANNELS``, every cycle of a run at
    ``rate_hz`` on ``params``).

    The tip's angular speed is recovered from the recorded q2 by central differences of
    δ_t = γL tan q2 at the control rate (exact to O(h²) for the smooth plant).
    """
    if not np.all(np.isfinite(data)):
        return PeakSpeeds(math.inf, math.inf, False)
    names = sk.MOTION_RECORD.names or ()
    qd1 = data[:, names.index("q1_dot_rad_s")]
    tip_rate = np.gradient(data[:, names.index("tip_deflection_m")], 1.0 / rate_hz)
    tip = qd1 + tip_rate / params.total_length_m
    return PeakSpeeds(float(np.max(np.abs(qd1))), float(np.max(np.abs(tip))), True)
