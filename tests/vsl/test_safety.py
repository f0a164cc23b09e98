"""HIC against closed forms and brute force; eqs. (59)–(62); the CFC filter; ISO/TS 15066."""

import math

import numpy as np
import pytest
from scipy import signal
from scipy.integrate import solve_ivp

from vsl.iso15066 import BODY_REGIONS, transient_speed_limit
from vsl.safety import (
    cfc_filter,
    effective_mass,
    hic,
    hic15_mass_spring_mass,
    hic_of_half_sine,
    joint_velocity_limit,
    mass_spring_mass_constant,
    max_safe_speed,
)

FS = 20_000.0


def padded(pulse, before=0.01, after=0.03):
    return np.concatenate([np.zeros(int(before * FS)), pulse, np.zeros(int(after * FS))])


def brute_force_hic(a, fs, window):
    """All pairs (i, j) with j − i ≤ window·fs, trapezoidal areas, in plain numpy."""
    cum = np.concatenate([[0.0], np.cumsum(0.5 * (a[1:] + a[:-1]) / fs)])
    w = math.floor(window * fs * (1 + 1e-12))
    best = (0.0, 0, 0)
    for k in range(1, min(w, a.size - 1) + 1):
        area = cum[k:] - cum[:-k]
        val = np.where(area > 0, np.maximum(area, 0) ** 2.5 / (k / fs) ** 1.5, 0.0)
        i = int(np.argmax(val))
        if val[i] > best[0]:
            best = (float(val[i]), i, i + k)
    return best


@pytest.mark.parametrize(("amp", "dur"), [(50.0, 0.004), (80.0, 0.010), (30.0, 0.050)])
def test_rectangular_pulse(amp, dur):
    a = padded(np.full(round(dur * FS) + 1, amp))
    r = hic(a, FS)
    # the trapezoid smears each edge over one sample; compare with the closed form A^2.5·min(T, W)
    assert r.value == pytest.approx(amp**2.5 * min(dur, 0.015), rel=2e-3)
    assert r.window_s <= 0.015 + 1e-12


@pytest.mark.parametrize(("amp", "dur"), [(100.0, 0.004), (60.0, 0.020), (40.0, 0.060)])
def test_half_sine_pulse_against_its_closed_form(amp, dur):
    t = np.arange(round(dur * FS) + 1) / FS
    a = padded(amp * np.sin(np.pi * t / dur))
    r = hic(a, FS)
    assert r.value == pytest.approx(hic_of_half_sine(amp, dur), rel=1e-3)
    if 0.67023 * dur <= 0.015:  # the optimal centred window fits: HIC = 0.414646 A^2.5 T
        assert r.value == pytest.approx(0.414646 * amp**2.5 * dur, rel=1e-3)
        assert r.window_s == pytest.approx(0.67023 * dur, abs=2 / FS)
    else:
        assert r.window_s == pytest.approx(0.015, abs=1 / FS)


def test_random_signals_against_brute_force():
    rng = np.random.default_rng(15)
    for _ in range(40):
        n = int(rng.integers(400, 1500))
        fs = float(rng.choice([5e3, 1e4, 2e4]))
        a = np.abs(rng.normal(0, 20, n)) * (rng.random(n) < rng.uniform(0.05, 1))
        if rng.random() < 0.3:
            a = a - rng.uniform(0, 10)  # windows with negative means must count as 0
        window = min(0.015, (n - 1) / fs)
        ref, i, j = brute_force_hic(a, fs, window)
        r = hic(a, fs, window)
        assert r.value == pytest.approx(ref, rel=1e-12, abs=1e-12)
        if ref > 0:
            assert (r.t1_s, r.t2_s) == (i / fs, j / fs)


@pytest.mark.slow
def test_many_random_signals_against_brute_force():
    rng = np.random.default_rng(16)
    for _ in range(2000):
        n = int(rng.integers(50, 800))
        a = rng.gamma(rng.uniform(0.2, 3), 10, n)
        ref, _, _ = brute_force_hic(a, FS, min(0.015, (n - 1) / FS))
        assert hic(a, FS, min(0.015, (n - 1) / FS)).value == pytest.approx(ref, rel=1e-12)


def test_eq_59_constant_is_the_half_sine_result_with_g_9_8():
    assert mass_spring_mass_constant(9.8) == pytest.approx(0.00433, abs=5e-6)


def _simulate_mass_spring_mass(k_c, m_h, m_r, v, fs=1e6):
    """Undamped contact spring between two free masses, integrated finely (exact in closed
    form too, but integrate it to be an independent check); head acceleration in g."""
    mu = m_h * m_r / (m_h + m_r)
    t_contact = math.pi * math.sqrt(mu / k_c)
    t = np.arange(int(1.6 * t_contact * fs) + 1) / fs
    xr, vr, xh, vh = 0.0, v, 0.0, 0.0
    acc = np.zeros(t.size)
    dt = 1 / fs
    for n in range(t.size):
        f = k_c * max(xr - xh, 0.0)
        acc[n] = f / m_h
        # velocity Verlet
        vr -= 0.5 * dt * f / m_r
        vh += 0.5 * dt * f / m_h
        xr += dt * vr
        xh += dt * vh
        f = k_c * max(xr - xh, 0.0)
        vr -= 0.5 * dt * f / m_r
        vh += 0.5 * dt * f / m_h
    return acc / 9.8, fs


@pytest.mark.parametrize(("k_c", "m_r", "v"), [(1e5, 0.3, 0.3), (5e4, 1.0, 0.5)])
def test_eq_59_against_a_simulated_mass_spring_mass_impact(k_c, m_r, v):
    acc, fs = _simulate_mass_spring_mass(k_c, 2.5, m_r, v)
    pad = np.concatenate([acc, np.zeros(int(0.02 * fs))])
    numeric = hic(pad[::10], fs / 10).value
    assert hic15_mass_spring_mass(k_c, 2.5, m_r, v) == pytest.approx(numeric, rel=2e-3)


def test_eq_60_limits_and_eq_62_inverts_eq_59():
    m = effective_mass(np.array([1e-9, 1e12]), 0.2, 0.1, 1000.0)
    np.testing.assert_allclose(m, [0.2, 0.3], rtol=1e-9)
    kw = {"contact_stiffness_n_per_m": 1e5, "head_mass_kg": 2.5, "m_end_kg": 0.2,
          "m_rot_kg": 0.1, "eta_n_per_m": 1000.0}
    v = max_safe_speed(hic_max=10.0, k_min_n_per_m=140.0, **kw)
    m_r = effective_mass(140.0, 0.2, 0.1, 1000.0)
    assert hic15_mass_spring_mass(1e5, 2.5, m_r, v) == pytest.approx(10.0, rel=1e-12)
    # softer links allow faster motion
    assert max_safe_speed(10.0, 140.0, **kw) > max_safe_speed(10.0, 3900.0, **kw)


def test_joint_velocity_limit_is_the_papers_conversion():
    assert joint_velocity_limit(0.31, 0.31) == pytest.approx(1.0)


def test_cfc_1000_frequency_response_meets_j211():
    fs = 20_000.0
    n = 20_000
    t = np.arange(n) / fs
    gains = {}
    for f in (10.0, 100.0, 1000.0, 1650.0, 3000.0):
        x = np.sin(2 * np.pi * f * t)
        y = cfc_filter(x, fs)
        mid = slice(n // 4, 3 * n // 4)
        gains[f] = 20 * np.log10(np.std(y[mid]) / np.std(x[mid]))
    assert abs(gains[10.0]) < 0.05 and abs(gains[100.0]) < 0.1
    assert -1.0 < gains[1000.0] < 0.5  # J211 corridor at CFC: +0.5 / −1 dB
    assert gains[1650.0] == pytest.approx(-3.0, abs=1.0)  # F_H = 1650 Hz
    assert gains[3000.0] < -10
    # phaseless: a filtered pulse stays centred
    pulse = signal.windows.gaussian(2001, 40)
    y = cfc_filter(pulse, fs)
    assert int(np.argmax(y)) == 1000


def _peak_contact_force(m_robot: float, m_body: float, k: float, v: float) -> float:
    """Peak force of a robot mass striking a free body mass through a linear spring, by an
    independent integration (scipy RK45), not by the formula under test."""
    def rhs(_t, y):
        f = k * max(y[0] - y[1], 0.0)
        return [y[2], y[3], -f / m_robot, f / m_body]

    t_end = 2 * math.pi * math.sqrt(1 / (k * (1 / m_robot + 1 / m_body)))
    sol = solve_ivp(rhs, (0, t_end), [0.0, 0.0, v, 0.0], max_step=t_end / 4000, rtol=1e-10,
                    atol=1e-14)
    return float(np.max(k * np.maximum(sol.y[0] - sol.y[1], 0.0)))


def test_iso15066_speed_limit_and_head_refusal():
    """At the permitted speed, a simulated transient contact peaks exactly at ISO/TS 15066's
    transient force limit, twice the quasi-static value of Table A.2 (back of the hand: 140 N,
    0.6 kg, 75 N/mm; chest: 140 N, 40 kg, 25 N/mm)."""
    for region, quasi_static, m_body, k in (("back_of_hand", 140.0, 0.6, 75e3),
                                             ("chest", 140.0, 40.0, 25e3)):
        v = transient_speed_limit(region, 1.0)
        assert _peak_contact_force(1.0, m_body, k, v) == pytest.approx(2 * quasi_static,
                                                                       rel=1e-3)
        # and the table holds the standard's values
        body = BODY_REGIONS[region]
        assert (body.max_force_quasi_static_n, body.effective_mass_kg,
                body.spring_constant_n_per_m) == (quasi_static, m_body, k)
    m_r = 1.0
    with pytest.raises(ValueError, match="permits no transient contact with the skull"):
        transient_speed_limit("skull_forehead", m_r)
    head = transient_speed_limit("skull_forehead", m_r, allow_head=True)
    assert head == pytest.approx(130 / math.sqrt(1 / (1 / 4.4 + 1) * 150e3))
    with pytest.raises(ValueError, match="region must be one of"):
        transient_speed_limit("elbow", 1.0)


@pytest.mark.parametrize(
    ("call", "needle"),
    [
        (lambda: hic([], FS), "at least 2 samples"),
        (lambda: hic([1.0, math.nan, 2.0], FS), "accel_g must be finite"),
        (lambda: hic(np.ones(100), 0.0), "sample_rate_hz must be > 0"),
        (lambda: hic(np.ones(100), FS), r"max_window_s \(0.015 s\) is longer than the record"),
        (lambda: hic(np.ones(1000), FS, -1.0), "max_window_s must be > 0"),
        (lambda: hic(np.ones((10, 10)), FS, 1e-4), "1-D signal"),
        (lambda: hic15_mass_spring_mass(-1.0, 2.5, 0.3, 0.3), "contact_stiffness_n_per_m"),
        (lambda: hic15_mass_spring_mass(1e5, 0.0, 0.3, 0.3), "head_mass_kg must be > 0"),
        (lambda: hic15_mass_spring_mass(1e5, 2.5, 0.3, math.inf), "speed_m_s must be finite"),
        (lambda: effective_mass(100.0, 0.2, 0.1, -5.0), "eta_n_per_m must be > 0"),
        (lambda: effective_mass(-100.0, 0.2, 0.1, 5.0), "k_link_n_per_m must be > 0"),
        (lambda: max_safe_speed(0.0, 140, 1e5, 2.5, 0.2, 0.1, 1e3), "hic_max must be > 0"),
        (lambda: joint_velocity_limit(0.3, 0.0), "radius_m must be > 0"),
        (lambda: cfc_filter(np.ones(100), 2000.0), "sample_rate_hz must exceed"),
        (lambda: cfc_filter(np.ones(5), FS), "at least 16 samples"),
    ],
)
def test_bad_input_names_the_argument(call, needle):
    with pytest.raises(ValueError, match=needle):
        call()


def test_safety_model_defaults_are_the_rigs_tip_masses():
    from vsl.params import RigParams
    from vsl.safety import SafetyModel, tip_masses

    m_end, m_rot = tip_masses(RigParams())
    model = SafetyModel()
    assert model.m_end_kg == pytest.approx(m_end, abs=1e-4)
    assert model.m_rot_kg == pytest.approx(m_rot, abs=1e-4)
    # by hand from the geometry (eqs. 3-6), not from the mass matrix code: a rigid arm's
    # inertia about the axis, and what moves with q2 when the hub is held, seen at the tip
    p = RigParams()
    g, length = p.prb_gamma, p.flexible_length_m
    a, b = p.hub_radius_m + (1 - g) * length / 2, g * length / 2
    c, d = p.payload_radius_m + (1 - g) * length, g * length
    rigid = (p.motor_inertia_kg_m2 + p.payload_inertia_kg_m2 + 2 * p.link_inertia
             + 2 * p.link_mass_kg * (a + b) ** 2 + p.payload_mass_kg * (c + d) ** 2)
    assert m_end + m_rot == pytest.approx(rigid / p.total_length_m**2, rel=1e-12)
    # M_end: the mass seen at the tip when the hub is held, from the kinetic energy of the
    # moving points (numerically differentiated positions), not from the δ of eq. (8)
    w = 1e-3  # q̇2 [rad/s], q1 held, at q2 = 0

    def pos(r_root, r_seg, q2):
        return np.array([r_root + r_seg * math.cos(q2), r_seg * math.sin(q2)])

    h = 1e-7
    v_mid = (pos(a, b, h) - pos(a, b, -h)) / (2 * h) * w
    v_tip = (pos(c, d, h) - pos(c, d, -h)) / (2 * h) * w
    kinetic = (2 * 0.5 * p.link_mass_kg * v_mid @ v_mid + 0.5 * p.payload_mass_kg * v_tip @ v_tip
               + 2 * 0.5 * p.link_inertia * w**2)
    assert m_end == pytest.approx(2 * kinetic / (v_tip @ v_tip), rel=1e-7)


def test_safety_model_speed_limit_round_trips_and_softer_is_faster():
    from vsl.safety import SafetyModel

    model = SafetyModel()
    vc = model.velocity_limit_rad_s(hic_max=0.01, k_min_n_per_m=165.5)
    v = vc * model.contact_radius_m
    assert model.hic15(165.5, v) == pytest.approx(0.01, rel=1e-12)
    assert model.velocity_limit_rad_s(0.01, 165.5) > model.velocity_limit_rad_s(0.01, 3900.0)


def test_safety_model_errs_on_the_safe_side_of_the_simulated_impacts():
    from vsl.impact import ImpactExperiment, simulate_impact
    from vsl.safety import SafetyModel

    model = SafetyModel()
    for mode in ("CSL", "VSL"):
        for v in (0.15, 0.31, 0.5):
            sim = simulate_impact(ImpactExperiment(link_mode=mode, impact_speed_m_s=v)).metrics
            predicted = model.hic15(sim.k_link_n_per_m, v)
            assert sim.hic15_first_phase <= predicted * 1.01  # conservative up to 0.5 m/s
            assert predicted < 1.6 * sim.hic15_first_phase  # and not uselessly so


def test_eq_59_constant_to_five_digits():
    # 2 x^−1.5 sin(x)^2.5 / 9.8^2.5 with tan x = 5x/3 (NOTES.md): 0.0043327, not 0.004336
    assert mass_spring_mass_constant(9.8) == pytest.approx(0.0043327, abs=5e-8)


def _rigid_first_phase_hic(ks, speed):
    from vsl.impact import ImpactExperiment, simulate_impacts

    exps = [ImpactExperiment(link_mode="CSL", covering="rigid", impact_speed_m_s=speed,
                             k_min_n_per_m=min(140.0, k), k_max_n_per_m=k) for k in ks]
    return np.array([r.metrics.hic15_first_phase for r in simulate_impacts(exps)])


def _minimax_misfit(ks, sim, eta, speed, m_end, m_rot):
    """Largest relative misfit of eq. (61) to ``sim`` for this η, at its best K_C (HIC ∝
    K_C^¾, so the best K_C scales every prediction by the same factor)."""
    m_r = effective_mass(ks, m_end, m_rot, eta)
    ratio = np.array([hic15_mass_spring_mass(1e5, 2.5, float(m), speed) for m in m_r]) / sim
    return (ratio.max() - ratio.min()) / (ratio.max() + ratio.min())


def test_calibration_guard_eta_is_only_bounded_by_the_rigid_impact():
    """CALIBRATION GUARD (it depends on CONTACTS["rigid"]): the simulated first-phase HIC
    varies so little across K_L that every η from 7e4 N/m to 1e10 N/m fits eq. (61) within
    1 % (η is a lower bound, not a value), while η well below the contact's stiffness does not
    fit (the decoupling eq. 60 would predict is not there)."""
    from vsl.params import RigParams
    from vsl.safety import tip_masses

    ks = np.array([165.5, 300.0, 600.0, 1000.0, 2000.0, 3900.0])
    sim = _rigid_first_phase_hic(ks, 0.5)
    m_end, m_rot = tip_masses(RigParams())
    for eta in (7.5e4, 1.8e5, 1e6, 1e10):
        assert _minimax_misfit(ks, sim, eta, 0.5, m_end, m_rot) < 0.01
    assert _minimax_misfit(ks, sim, 1e3, 0.5, m_end, m_rot) > 0.05


def test_the_labs_velocity_limit_is_safe_whatever_eta_is():
    """The lab's VC (eq. 62, HIC_max 0.01, K_min 140 N/m) for every η in the range that fits,
    plus the supervisor's 5 % trip margin, against the simulated impact at that speed."""
    from dataclasses import replace

    from vsl.impact import ImpactExperiment, simulate_impacts
    from vsl.safety import SafetyModel

    base = SafetyModel()
    vcs = [replace(base, eta_n_per_m=eta).velocity_limit_rad_s(0.01, 140.0)
           for eta in (7e4, 1.8e5, 1e6, 1e10)]
    assert base.velocity_limit_rad_s(0.01, 140.0) == pytest.approx(1.0435, abs=5e-4)
    assert max(vcs) - min(vcs) < 1e-3  # η does not matter within the range
    v = max(vcs) * 1.05 * base.contact_radius_m
    exps = [ImpactExperiment(link_mode="VSL", impact_speed_m_s=v, k_min_n_per_m=140.0),
            ImpactExperiment(link_mode="CSL", impact_speed_m_s=v)]  # K_L = K_max: the worst
    for r in simulate_impacts(exps):
        assert r.metrics.hic15 <= 0.01
