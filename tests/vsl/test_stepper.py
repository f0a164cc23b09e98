"""The public motion stepper and its speed supervisor, checked against the unsupervised loop."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vsl.control import ControllerGains
from vsl.params import RigParams
from vsl.sim import CHANNELS, Imperfections, MotionExperiment, simulate_motion
from vsl.stepper import MotionStepper, SpeedSupervisor, peak_speeds

pytestmark = pytest.mark.safety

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
    # from the cut on, only the drive's dynamic braking acts: τ = −b q̇1, saturated
    b = SpeedSupervisor(TRIP).brake_nms_per_rad(RigParams())
    tau_max = RigParams().motor_torque_limit_nm
    np.testing.assert_array_equal(got[cut:, TAU], np.clip(-b * got[cut:, QD1], -tau_max, tau_max))
    assert np.all(got[cut:, TAU] * got[cut:, QD1] <= 0.0)  # it only takes energy out
    assert st.trip.t_s < st.trip.torque_off_t_s
    assert np.all(np.isfinite(got))
    free = MotionStepper(exp, supervisor=SpeedSupervisor(TRIP, dynamic_braking=False))
    unbraked = free.run_to_end()
    assert np.all(unbraked[cut:, TAU] == 0.0)
    assert np.max(np.abs(got[:, QD1])) < np.max(np.abs(unbraked[:, QD1]))  # braking helps


def test_on_a_plant_unlike_the_model_the_supervisor_holds_the_speed() -> None:
    """Layer 2 for when layer 1's model is wrong: true payload and hub inertia ±50 % of the
    model, friction, mismatch and AC/JC across the API's ranges, the paper's gains, VC up to the
    limit: the run never goes 15 % past the limit and ends at rest."""
    from dataclasses import replace

    rng = np.random.default_rng(11)
    limit = TRIP / 1.05
    for _ in range(12):
        imp = Imperfections(coulomb_friction_nm=rng.uniform(0, 0.2),
                            viscous_friction_nms_per_rad=rng.uniform(0, 0.1),
                            nominal_payload_scale=rng.uniform(0.5, 2),
                            nominal_inertia_scale=rng.uniform(0.5, 2),
                            pressure_lag_s=rng.uniform(0, 1))
        exp = MotionExperiment(controller=str(rng.choice(["PD", "PDESO", "PDESODF"])),
                               v_max_rad_s=rng.uniform(0.95, 1.04),
                               a_max_rad_s2=rng.uniform(0.5, 50),
                               j_max_rad_s3=rng.uniform(0.5, 500),
                               target_angle_rad=rng.uniform(-6, 6), settle_s=0.3,
                               imperfections=imp)
        plant = replace(RigParams(), payload_mass_kg=0.08 * rng.uniform(0.5, 1.5),
                        motor_inertia_kg_m2=0.00227 * rng.uniform(0.5, 1.5))
        st = MotionStepper(exp, plant, SpeedSupervisor(TRIP))
        got = st.run_to_end()
        tip = got[:, QD1] + np.gradient(got[:, TIP], 1 / exp.control_rate_hz) / 0.31
        assert max(np.max(np.abs(got[:, QD1])), np.max(np.abs(tip))) < 1.15 * limit
        if st.trip is not None:  # a stopped run ends at rest
            assert abs(got[-1, QD1]) < 0.05 * TRIP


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
