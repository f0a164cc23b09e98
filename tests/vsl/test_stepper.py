"""The public motion stepper and its speed supervisor, checked against the unsupervised loop."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vsl.control import ControllerGains
from vsl.params import RigParams
from vsl.sim import CHANNELS, MotionExperiment, simulate_motion
from vsl.stepper import MotionStepper, SpeedSupervisor, peak_speeds

QD1 = CHANNELS.index("q1_dot_rad_s")
REF_V = CHANNELS.index("q1_dot_ref_rad_s")
TAU = CHANNELS.index("torque_nm")
TIP = CHANNELS.index("tip_deflection_m")
TRIP = 1.0435 * 1.05  # the lab's default: eq. (62) at HIC_max 0.01, + 5 %


@pytest.mark.parametrize("seed", range(3))
def test_chunked_stepping_equals_one_call(seed: int) -> None:
    """Any split into chunks gives the same samples, bit for bit, as simulate_motion."""
    rng = np.random.default_rng(seed)
    exp = MotionExperiment(controller=("PD", "PDESO", "PDESODF")[seed], seed=seed)
    whole = simulate_motion(exp).data
    st = MotionStepper(exp)
    parts = []
    while not st.finished:
        parts.append(st.step(int(rng.integers(1, 3000))))
    got = np.concatenate(parts).astype(np.float32)
    assert got.shape == whole.shape
    assert np.array_equal(got, whole)


def test_supervisor_does_nothing_below_the_trip_speed() -> None:
    exp = MotionExperiment()
    st = MotionStepper(exp, supervisor=SpeedSupervisor(TRIP))
    assert np.array_equal(st.run_to_end().astype(np.float32), simulate_motion(exp).data)
    assert st.trip is None


def test_trip_happens_at_the_first_overspeed_sample_and_the_arm_comes_to_rest() -> None:
    """VC above the limit: the supervised run equals the free run up to the first sample whose
    hub or tip speed exceeds the trip speed, then stops (jerk-limited) and rests."""
    exp = MotionExperiment(v_max_rad_s=1.2)
    free = MotionStepper(exp).run_to_end()
    p = RigParams()
    tip_rate = np.gradient(free[:, TIP], 1 / exp.control_rate_hz)
    speed = np.maximum(np.abs(free[:, QD1]), np.abs(free[:, QD1] + tip_rate / p.total_length_m))
    first = int(np.argmax(speed > TRIP))
    st = MotionStepper(exp, supervisor=SpeedSupervisor(TRIP))
    got = st.run_to_end()
    assert st.trip is not None and st.trip.torque_off_t_s is None
    # the stepper checks the exact state; the oracle's tip speed is a finite difference
    assert abs(round(st.trip.t_s * exp.control_rate_hz) - first) <= 1
    n = round(st.trip.t_s * exp.control_rate_hz)
    assert np.array_equal(got[:n], free[:n])
    assert st.trip.speed_rad_s > TRIP
    # after the trip the reference brakes monotonically, within the run's jerk limit
    ref_v = got[n:, REF_V]
    assert ref_v[0] == pytest.approx(st.trip.hub_speed_rad_s, abs=1e-9)  # from the measured
    assert np.all(np.diff(np.abs(ref_v)) <= 1e-12)
    jerk = np.diff(ref_v, 2) * exp.control_rate_hz**2
    assert np.max(np.abs(jerk)) <= exp.j_max_rad_s3 * 1.01
    assert abs(got[-1, QD1]) < 0.05 * TRIP
    assert np.max(np.abs(got[n:, QD1])) < 1.1 * st.trip.speed_rad_s
    assert len(got) < len(free)  # stopped early, not run to the end of the plan


def test_unstable_gains_cut_the_torque() -> None:
    """An unstable loop (kp = 10000, kd = 1) does not slow down when told to stop: the
    supervisor cuts the torque, and from then on the motor applies none."""
    exp = MotionExperiment(controller="PDESO", gains=ControllerGains(kp=10000, kd=1))
    assert simulate_motion(exp).metrics.peak_speed_rad_s > 5  # unsupervised it runs away
    st = MotionStepper(exp, supervisor=SpeedSupervisor(TRIP))
    got = st.run_to_end()
    assert st.trip is not None and st.trip.torque_off_t_s is not None
    cut = round(st.trip.torque_off_t_s * exp.control_rate_hz)
    assert np.all(got[cut:, TAU] == 0.0)
    assert np.any(got[:cut, TAU] != 0.0)
    assert st.trip.t_s < st.trip.torque_off_t_s
    assert np.all(np.isfinite(got))


def test_requested_stop_is_jerk_limited_and_ends_at_rest() -> None:
    exp = MotionExperiment()
    st = MotionStepper(exp)
    st.step(3000)  # 1.5 s: cruising
    st.stop()
    rest = st.run_to_end()
    ref_v = rest[:, REF_V]
    assert abs(ref_v[0]) > 0.5 and ref_v[-1] == 0.0
    jerk = np.diff(ref_v, 2) * exp.control_rate_hz**2
    assert np.max(np.abs(jerk)) <= exp.j_max_rad_s3 * 1.01
    acc = np.diff(ref_v) * exp.control_rate_hz
    assert np.max(np.abs(acc)) <= exp.a_max_rad_s2 * 1.01


@pytest.mark.parametrize("controller", ["PD", "PDESO", "PDESODF"])
def test_predicted_peak_is_where_the_supervisor_would_trip(controller: str) -> None:
    """The prediction (recorded samples, tip rate by finite differences) and the supervisor
    (exact state, analytic tip rate) agree on the run's peak speed to 0.1 %."""
    exp = MotionExperiment(controller=controller)
    peak = peak_speeds(exp)
    assert peak.finite and math.isfinite(peak.max_rad_s)
    above = MotionStepper(exp, supervisor=SpeedSupervisor(peak.max_rad_s * 1.001))
    above.run_to_end()
    assert above.trip is None
    below = MotionStepper(exp, supervisor=SpeedSupervisor(peak.max_rad_s * 0.999))
    below.run_to_end()
    assert below.trip is not None


def test_step_validates_its_argument() -> None:
    st = MotionStepper(MotionExperiment())
    for bad in (0, -1, 1.5):
        with pytest.raises(ValueError, match="n must be"):
            st.step(bad)  # type: ignore[arg-type]
