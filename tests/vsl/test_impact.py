"""The impact simulation: energy, convergence, the paper's qualitative findings, bad input."""

from dataclasses import replace

import numpy as np
import pytest

from vsl.contact import CONTACTS, ContactLaw, HeadParams, contact_phases
from vsl.impact import ImpactExperiment, simulate_impact, simulate_impacts
from vsl.model import total_energy
from vsl.params import RigParams
from vsl.sim import Imperfections


def _energy(result, params, law, head):
    q = np.column_stack([result.q1_rad, result.q2_rad]).astype(float)
    qd = np.column_stack([result.q1_dot_rad_s, result.q2_dot_rad_s]).astype(float)
    k_link = result.metrics.k_link_n_per_m
    arm = total_energy(params, q, qd, k_link)
    xh = np.asarray(result.head_position_m, float)
    vh = np.asarray(result.head_velocity_m_s, float)
    head_e = 0.5 * head.mass_kg * vh**2 + 0.5 * head.translational_stiffness_n_per_m * xh**2
    pen = np.maximum(np.asarray(result.penetration_m, float), 0.0)
    contact = law.stiffness * pen ** (law.exponent + 1) / (law.exponent + 1)
    return arm + head_e + contact


@pytest.mark.parametrize("covering", ["rigid", "foam"])
def test_energy_is_conserved_through_an_elastic_impact(covering):
    params = replace(RigParams(), link_damping_nms_per_rad=0.0)
    law = replace(CONTACTS[covering], restitution=1.0)
    head = HeadParams(neck_damping_ratio=0.0)
    exp = ImpactExperiment(covering=covering, contact=law, head=head,
                           imperfections=Imperfections.none(), force_threshold_n=1e-3,
                           detection_delay_s=0.0, record_s=0.05)
    r = simulate_impact(exp, params)
    after_cut = np.flatnonzero((np.asarray(r.torque_nm) == 0) & (r.t > 0))[0]
    e = _energy(r, params, law, head)[after_cut:]
    assert np.max(np.abs(e - e[0])) / e[0] < 1e-5


def test_impact_converges_with_the_plant_rate():
    a = simulate_impact(ImpactExperiment(plant_rate_hz=80_000.0)).metrics
    b = simulate_impact(ImpactExperiment(plant_rate_hz=320_000.0)).metrics
    assert a.peak_force_n == pytest.approx(b.peak_force_n, rel=1e-3)
    assert a.hic15 == pytest.approx(b.hic15, rel=5e-3)
    assert a.first_phase_duration_s == pytest.approx(b.first_phase_duration_s, abs=1e-4)


def _pair(covering, **kw):
    return simulate_impacts([ImpactExperiment(link_mode=m, covering=covering, **kw)
                             for m in ("CSL", "VSL")])


def _peak_force_after_first_phase(result):
    later = result.t > result.metrics.phases_s[0][1] + 1e-9
    return float(np.max(np.asarray(result.contact_force_n)[later], initial=0.0))


def test_calibration_guard_rigid_impact_has_two_phases_the_first_about_4_ms():
    """CALIBRATION GUARD, not a validation: CONTACTS["rigid"] (k, n, e) was chosen by
    `experiments/02_impact_test.py --calibrate` to produce §4.3's rigid impact at 0.31 m/s.
    A failure says the calibration no longer holds (re-run the search), not that physics broke."""
    csl_r, vsl_r = _pair("rigid")
    csl, vsl = csl_r.metrics, vsl_r.metrics
    assert vsl.k_link_n_per_m < 200 < 3800 < csl.k_link_n_per_m
    assert len(csl.phases_s) == 2  # the paper: two phases, no contact between them
    assert 0.003 < csl.first_phase_duration_s < 0.005  # the paper measured about 4 ms
    assert 0.007 < csl.phases_s[1][0] < 0.013  # the second starts ≈ 10 ms after the first
    # the first phase ends long before the link can deflect: VSL ≈ CSL, and not above
    assert vsl.hic15_first_phase == pytest.approx(csl.hic15_first_phase, rel=0.1)
    assert vsl.hic15_first_phase < csl.hic15_first_phase
    # ... while after it the VSL is gentler (the paper's second phase)
    assert _peak_force_after_first_phase(vsl_r) < _peak_force_after_first_phase(csl_r)


def test_calibration_guard_foam_impact_has_one_phase_and_a_larger_reduction():
    """CALIBRATION GUARD, not a validation: CONTACTS["foam"] was chosen by
    `experiments/02_impact_test.py --calibrate` to produce §4.3's soft impact at 0.31 m/s:
    one phase, the torque cut by the threshold, VSL lowering HIC more than against the bare
    arm."""
    csl, vsl = (r.metrics for r in _pair("foam"))
    rigid_csl, rigid_vsl = (r.metrics for r in _pair("rigid"))
    assert len(csl.phases_s) == len(vsl.phases_s) == 1  # a single phase
    assert csl.torque_cut_s is not None and vsl.torque_cut_s is not None
    assert csl.first_phase_duration_s > 5 * rigid_csl.first_phase_duration_s
    foam_ratio, rigid_ratio = vsl.hic15 / csl.hic15, rigid_vsl.hic15 / rigid_csl.hic15
    assert foam_ratio < 0.8 * rigid_ratio < 0.8  # a much larger reduction than the rigid one
    assert vsl.peak_force_n < csl.peak_force_n


def test_vsl_helps_more_the_softer_the_contact():
    """A property of the model, whatever the calibration: the link decouples the hub only when
    it is soft compared with the contact (eq. 60 with η ~ K_C), so the VSL/CSL HIC ratio falls
    with the contact stiffness (checked on linear laws two decades apart)."""
    ratios = []
    for k in (3e5, 3e4, 3e3):
        law = ContactLaw(k, 1.0, 0.9)
        csl, vsl = (r.metrics for r in _pair("foam", contact=law))
        ratios.append(vsl.hic15_first_phase / csl.hic15_first_phase)
    assert ratios[0] > ratios[1] > ratios[2]
    assert ratios[0] > 0.95 and ratios[2] < 0.85


def test_the_torque_is_cut_after_the_threshold_and_delay():
    r = simulate_impact(ImpactExperiment(detection_delay_s=0.002))
    m = r.metrics
    force = np.asarray(r.contact_force_n)
    crossing = r.t[np.argmax(force > 5.0)]
    assert m.torque_cut_s == pytest.approx(crossing + 0.002, abs=1e-9)
    tau = np.asarray(r.torque_nm)
    assert np.all(tau[r.t >= m.torque_cut_s + 0.0005] == 0.0)  # from the next control cycle


CONTROL_DT = 1 / 2000.0  # the control loop's cycle: the rig's fallbacks act on its ticks
NO_FALLBACK = {"contact_cut_s": 10.0, "contact_cut_rad": 10.0}


def _cut_index(r) -> int:
    """First sample at which the recorded torque is zero for good (from the trace itself)."""
    tau = np.asarray(r.torque_nm)
    on = np.flatnonzero(tau != 0.0)
    return int(on[-1]) + 1


@pytest.mark.safety
def test_a_threshold_never_reached_is_cut_by_the_time_bound():
    """Weak foam at 0.1 m/s never reaches 5 N: the rig cuts the torque contact_cut_s after the
    first contact (at its next control cycle), and the motor presses the head no more."""
    exp = ImpactExperiment(covering="foam", impact_speed_m_s=0.1)
    r = simulate_impact(exp)
    m = r.metrics
    force = np.asarray(r.contact_force_n)
    assert force.max() < 5.0
    assert m.torque_cut_by == "contact_time"
    first_contact = r.t[np.argmax(force > 0)]
    assert first_contact + exp.contact_cut_s - 1e-9 <= r.t[_cut_index(r)] \
        <= first_contact + exp.contact_cut_s + CONTROL_DT + 1e-9
    assert m.torque_cut_s == pytest.approx(r.t[_cut_index(r)] - first_contact, abs=1e-4)


@pytest.mark.safety
@pytest.mark.parametrize("covering", ["rigid", "foam"])
def test_without_the_fallbacks_the_motor_would_press_the_head(covering):
    """The class of issue 19's finding 1: a threshold above any force the contact reaches.
    Without the rig's bounds the torque is never cut and the motor pushes to the end of the
    record; with them it is cut within contact_cut_s, and the torque is zero from then on."""
    exp = ImpactExperiment(covering=covering, force_threshold_n=1000.0)
    pressed = simulate_impact(replace(exp, **NO_FALLBACK))
    assert pressed.metrics.torque_cut_by is None
    assert np.count_nonzero(np.asarray(pressed.torque_nm)[pressed.t > 0.2]) > 0
    r = simulate_impact(exp)
    assert r.metrics.torque_cut_by == "contact_time"
    assert r.metrics.torque_cut_s <= exp.contact_cut_s + CONTROL_DT
    assert np.all(np.asarray(r.torque_nm)[r.t >= exp.contact_cut_s + CONTROL_DT] == 0.0)


@pytest.mark.safety
def test_the_angle_bound_cuts_when_the_hub_passes_the_contact_angle():
    """With a time bound too long to matter, the hub's travel past the contact angle θ_h
    cuts the torque. θ_h is where the planned trajectory is half-way (from the planner)."""
    from vsl.planning import plan_rest_to_rest

    exp = replace(ImpactExperiment(force_threshold_n=1000.0), contact_cut_s=10.0,
                  contact_cut_rad=0.004)
    motion = exp.motion_experiment(RigParams())
    traj = plan_rest_to_rest(motion.target_angle_rad, motion.v_max_rad_s,
                             motion.a_max_rad_s2, motion.j_max_rad_s3)
    theta_h = float(traj.sample(np.array(0.5 * traj.duration_s))[0])
    r = simulate_impact(exp)
    assert r.metrics.torque_cut_by == "contact_angle"
    q1 = np.asarray(r.q1_rad, dtype=np.float64)
    i = _cut_index(r)
    assert q1[i] - theta_h >= exp.contact_cut_rad - 1e-4  # past the bound when cut …
    before = r.t < r.t[i] - CONTROL_DT - 1e-9
    assert np.all(q1[before] - theta_h < exp.contact_cut_rad)  # … and not a cycle before


@pytest.mark.safety
def test_the_force_threshold_still_cuts_first_in_the_papers_four_tests():
    for link_mode in ("CSL", "VSL"):
        for covering in ("rigid", "foam"):
            m = simulate_impact(ImpactExperiment(link_mode=link_mode, covering=covering)).metrics
            assert m.torque_cut_by == "force_threshold", (link_mode, covering)
            assert m.torque_cut_s < 0.006


def test_record_layout_and_measured_speed():
    r = simulate_impact(ImpactExperiment(impact_speed_m_s=0.4))
    assert r.sample_rate_hz == 20_000.0
    assert r.t[0] == pytest.approx(-0.01, abs=1e-3)
    assert r.metrics.impact_speed_m_s == pytest.approx(0.4, rel=0.02)
    np.testing.assert_allclose(np.diff(r.t), 1 / 20_000.0, rtol=1e-9)
    # Newton on the head: m_h a = F − k_neck x − c_neck v, so at the peaks the recorded
    # acceleration and force agree to within the neck's largest force
    head = r.experiment.head
    neck = (head.translational_stiffness_n_per_m * np.max(np.abs(r.head_position_m))
            + head.damping_n_s_per_m * np.max(np.abs(r.head_velocity_m_s)))
    force_as_g = r.metrics.peak_force_n / (head.mass_kg * 9.8)
    assert abs(r.metrics.peak_head_accel_g - force_as_g) <= neck / (head.mass_kg * 9.8) + 1e-6


def test_faster_impacts_are_more_severe():
    ms = [simulate_impact(ImpactExperiment(impact_speed_m_s=v)).metrics for v in (0.2, 0.3, 0.4)]
    assert ms[0].hic15 < ms[1].hic15 < ms[2].hic15
    assert ms[0].peak_force_n < ms[1].peak_force_n < ms[2].peak_force_n


def test_simulate_impacts_keeps_order_in_parallel():
    exps = [ImpactExperiment(link_mode=m, impact_speed_m_s=v) for m in ("VSL", "CSL")
            for v in (0.25, 0.35)]
    par = simulate_impacts(exps, workers=2)
    ser = simulate_impacts(exps, workers=1)
    for p, s in zip(par, ser, strict=True):
        np.testing.assert_array_equal(p.data, s.data)
    with pytest.raises(ValueError, match=r"experiments\[0\] must be an ImpactExperiment"):
        simulate_impacts(["x"])  # type: ignore[list-item]


def test_contact_phases_merge_short_gaps():
    f = np.zeros(100)
    f[10:20] = 1.0
    f[22:30] = 1.0  # 2-sample gap: chatter at 20 kS/s with a 0.2 ms merge window
    f[60:70] = 1.0
    assert contact_phases(f, 20_000.0) == [(10, 29), (60, 69)]
    assert contact_phases(np.zeros(10), 20_000.0) == []


@pytest.mark.parametrize(
    ("kwargs", "needle"),
    [
        ({"link_mode": "stiff"}, "link_mode must be"),
        ({"covering": "rubber"}, "covering must be one of"),
        ({"impact_speed_m_s": 0.0}, "impact_speed_m_s must be in"),
        ({"impact_speed_m_s": float("nan")}, "impact_speed_m_s must be finite"),
        ({"force_threshold_n": -5.0}, "force_threshold_n must be > 0"),
        ({"detection_delay_s": -1.0}, "detection_delay_s must be ≥ 0"),
        ({"plant_rate_hz": 50_000.0}, "plant_rate_hz must be a multiple of 20000"),
        ({"record_s": 0.01}, "record_s must be ≥ 0.015"),
        ({"controller": "PID"}, "controller must be one of"),
        ({"k_max_n_per_m": 100.0}, "k_max_n_per_m must be ≥ k_min_n_per_m"),
    ],
)
def test_experiment_validation_names_the_field(kwargs, needle):
    with pytest.raises(ValueError, match=needle):
        ImpactExperiment(**kwargs)


@pytest.mark.parametrize(
    ("make", "needle"),
    [
        (lambda: ContactLaw(-1.0, 1.5, 0.5), "stiffness must be > 0"),
        (lambda: ContactLaw(1e6, 0.5, 0.5), "exponent must be in"),
        (lambda: ContactLaw(1e6, 1.5, 0.0), "restitution must be in"),
        (lambda: HeadParams(mass_kg=0.0), "mass_kg must be > 0"),
        (lambda: HeadParams(neck_lever_m=float("inf")), "neck_lever_m must be finite"),
    ],
)
def test_contact_and_head_validate(make, needle):
    with pytest.raises(ValueError, match=needle):
        make()


def _whole_move_peaks(approach):
    """Peak speeds of the approach's whole move: its samples so far and the rest of it."""
    from vsl.stepper import peaks_of

    rest = approach.stepper.run_to_end()
    return peaks_of(np.concatenate([approach.before, rest]),
                    approach.motion.control_rate_hz, approach.params)


@pytest.mark.safety
@pytest.mark.parametrize("link_mode", ["VSL", "CSL"])
def test_one_approach_serves_every_threshold_and_the_rest_of_the_move(link_mode):
    """What the interlock shares: impacts started from one approach equal impacts simulated
    on their own, whatever else was started from it first, and the move run on from the
    approach has the peaks of the whole move run in one piece."""
    from vsl.impact import impact_after, run_approach
    from vsl.stepper import peak_speeds

    exp = ImpactExperiment(link_mode=link_mode, impact_speed_m_s=0.2, seed=5)
    approach = run_approach(exp)
    for threshold in (5.0, 1000.0, 2.5):
        other = replace(exp, force_threshold_n=threshold)
        shared, alone = impact_after(approach, other), simulate_impact(other)
        np.testing.assert_array_equal(shared.data, alone.data)
        assert shared.metrics == alone.metrics
    assert _whole_move_peaks(approach) == peak_speeds(exp.motion_experiment(RigParams()))
    again = impact_after(approach, exp)  # after the move ran on: the hand-over was a copy
    np.testing.assert_array_equal(again.data, simulate_impact(exp).data)


@pytest.mark.safety
@pytest.mark.parametrize("lag_s", [0.0, 0.05])
def test_without_a_pressure_lag_a_move_split_in_two_is_not_the_whole_move(lag_s):
    """Why the interlock shares an approach only when the pressure lags its command: without a
    lag the loop takes the command as the pressure where a run resumes, so a move split where
    its stiffness changes differs from the move in one piece; with a lag it is the same."""
    from vsl.sim import MotionExperiment
    from vsl.stepper import MotionStepper

    exp = MotionExperiment(v_max_rad_s=0.6, imperfections=Imperfections(pressure_lag_s=lag_s))
    whole = MotionStepper(exp).run_to_end()
    split = MotionStepper(exp)
    parts = np.concatenate([split.step(1000), split.run_to_end()])  # 0.5 s: accelerating
    assert np.array_equal(parts, whole) == (lag_s > 0)


@pytest.mark.safety
def test_an_impact_refuses_another_moves_approach():
    from vsl.impact import impact_after, run_approach

    approach = run_approach(ImpactExperiment(impact_speed_m_s=0.2))
    for other in (ImpactExperiment(impact_speed_m_s=0.25),
                  ImpactExperiment(impact_speed_m_s=0.2, pre_contact_s=0.02),
                  ImpactExperiment(impact_speed_m_s=0.2, seed=1)):
        with pytest.raises(ValueError, match="approach was run for another move"):
            impact_after(approach, other)


@pytest.mark.parametrize("covering", ["rigid", "foam"])
def test_a_stage_apart_from_the_head_skips_only_what_would_add_zero(covering):
    """The RK4 stage of an impact skips the contact Jacobian where the tip is apart from the
    head; over seeded random states on both sides of contact (penetration within ±2 mm) its
    derivatives equal the full computation: contact_force's force and Jacobian through
    eq. (16) with generalised forces [τ − friction − F ∂δ/∂q1, −F ∂δ/∂q2]. (Equal as floats:
    apart, the old −F ∂δ/∂q2 was a zero of either sign, the new one is +0; a sign that RK4's
    sums never carry into a nonzero value.)"""
    from vsl import _impact_kernel as ik
    from vsl import _kernels as kern
    from vsl.impact import head_config
    from vsl.model import model_coefficients

    params = RigParams()
    exp = ImpactExperiment(covering=covering)
    hc = head_config(exp, params, theta_h=1.2)
    coeffs = model_coefficients(params)
    fc, fv, veps, k_link = 0.02, 0.01, 0.005, 1500.0
    rng = np.random.default_rng(19)
    apart = touching = 0
    for _ in range(4000):
        q2, w1, w2 = rng.normal(0, 0.05), rng.normal(0, 1.0), rng.normal(0, 5.0)
        xh, vh, tau = rng.normal(0, 1e-3), rng.normal(0, 0.3), rng.normal(0, 0.5)
        # q1 where the penetration is about a chosen value in [-2, 2] mm
        target = rng.uniform(-2e-3, 2e-3)
        q1 = hc.theta_rad + np.arcsin(np.clip((target + xh - hc.d_m * np.sin(q2))
                                              / (hc.c_m + hc.d_m), -1, 1))
        f, j1, j2, pen = ik.contact_force(hc, q1, q2, w1, w2, xh, vh)
        friction = fv * w1 + fc * np.tanh(w1 / veps)
        a1, a2 = kern.accelerations_forced(coeffs, q2, w1, w2, tau - friction - f * j1,
                                           -f * j2, k_link)
        ah = (f - hc.neck_stiffness_n_per_m * xh - hc.neck_damping_n_s_per_m * vh) / hc.mass_kg
        got = ik._derivs(coeffs, hc, q1, q2, w1, w2, xh, vh, tau, fc, fv, veps, k_link)
        assert got == (w1, w2, a1, a2, vh, ah), (q1, q2, w1, w2, xh, vh, tau)
        apart += pen <= 0
        touching += f > 0
    assert apart > 1000 and touching > 1000
