"""The rest-to-rest planner: closed forms, time-optimality against Ruckig and an LP, invariants."""

import math

import numpy as np
import pytest
import ruckig
from scipy.optimize import linprog

from vsl.planning import Profile, plan_durations, plan_rest_to_rest
from vsl.replanning import plan_to_rest


def ruckig_duration(d, v, a, j):
    inp = ruckig.InputParameter(1)
    inp.current_position, inp.target_position = [0.0], [d]
    inp.current_velocity = inp.current_acceleration = [0.0]
    inp.target_velocity = inp.target_acceleration = [0.0]
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = [v], [a], [j]
    traj = ruckig.Trajectory(1)
    assert ruckig.Ruckig(1).calculate(inp, traj) in (ruckig.Result.Working,
                                                     ruckig.Result.Finished)
    return traj.duration


def random_cases(n, seed):
    rng = np.random.default_rng(seed)
    d = 10 ** rng.uniform(-4, 3, n) * rng.choice([-1, 1], n)
    v, a, j = (10 ** rng.uniform(-2, 2, n) for _ in range(3))
    return d, v, a, j


def test_the_papers_motion_test_eq_87():
    tr = plan_rest_to_rest(math.pi, 1.0, 1.0, 1.0)
    assert tr.duration_s == pytest.approx(math.pi + 2, rel=1e-14)  # NOTES.md
    assert tr.profile == Profile.BOTH_REACHED  # on the 3/4 boundary, AC touched, plateau 0
    assert tr.phase_durations_s[1] == 0.0
    assert tr.reached_velocity_limit and tr.reached_acceleration_limit


@pytest.mark.parametrize(
    ("d", "v", "a", "j", "profile", "duration"),
    [
        # eq. (74): T = 4 (q_d / 2JC)^(1/3)
        (0.02, 1.0, 1.0, 1.0, Profile.NONE_REACHED, 4 * (0.02 / 2) ** (1 / 3)),
        # eq. (76): t1 = AC/JC, t2 = (√(AC(AC³+4 q_d JC²)) − AC²)/(2 AC JC), T = 2(t1 + t2)
        (1.0, 10.0, 0.5, 1.0, Profile.ACC_REACHED,
         2 * (0.5 + (math.sqrt(0.5 * (0.5**3 + 4 * 1.0)) - 0.25) / (2 * 0.5))),
        # eq. (80): T = q_d/VC + 2 √(VC/JC)
        (5.0, 0.5, 10.0, 1.0, Profile.VEL_REACHED, 5.0 / 0.5 + 2 * math.sqrt(0.5)),
        # eq. (84): T = 2 t3 + q_d/VC − t2 AC (AC + JC t2)/(JC VC), t1 = AC/JC, t2 = VC/AC
        (10.0, 2.0, 1.0, 2.0, Profile.BOTH_REACHED,
         2 * (0.5 + 2.0) + 10.0 / 2.0 - 2.0 * 1.0 * (1.0 + 2.0 * 2.0) / (2.0 * 2.0)),
    ],
)
def test_each_canonical_profile_against_the_papers_closed_forms(d, v, a, j, profile, duration):
    tr = plan_rest_to_rest(d, v, a, j)
    assert tr.profile == profile
    assert tr.duration_s == pytest.approx(duration, rel=1e-12)


def test_papers_necessary_conditions_classify_off_the_boundaries():
    d, v, a, j = random_cases(2000, 7)
    d = np.abs(d)
    _, prof = plan_durations(d, v, a, j)
    c74 = (j * (d / (2 * j)) ** (2 / 3) < v) & (j * (d / (2 * j)) ** (1 / 3) < a)
    c78 = (v * (a * a + j * v) / (a * j) > d) & (j * (d / (2 * j)) ** (1 / 3) > a)  # 2JC fixed
    c82 = (np.sqrt(v * j) < a) & (j * (d / (2 * j)) ** (2 / 3) > v)
    c86 = (v * (a * a + j * v) / (a * j) < d) & (np.sqrt(v * j) > a)
    for cond, p in ((c74, 1), (c78, 2), (c82, 3), (c86, 4)):
        assert np.all(prof[cond] == p)


def test_durations_equal_ruckigs_over_random_cases():
    d, v, a, j = random_cases(400, 2026)
    ours, _ = plan_durations(d, v, a, j)
    ref = np.array([ruckig_duration(*c) for c in zip(d, v, a, j, strict=True)])
    np.testing.assert_allclose(ours, ref, rtol=1e-8, atol=1e-12)


@pytest.mark.slow
def test_durations_equal_ruckigs_over_many_random_cases():
    d, v, a, j = random_cases(100_000, 99)
    ours, _ = plan_durations(d, v, a, j)
    ref = np.array([ruckig_duration(*c) for c in zip(d, v, a, j, strict=True)])
    np.testing.assert_allclose(ours, ref, rtol=1e-8, atol=1e-12)


def lp_feasible(duration, d, v, a, j, n=200):
    """Is there a piecewise-constant-jerk trajectory of this duration? (LP on n intervals)."""
    h = duration / n
    # variables: jerk per interval; states at nodes are linear in them
    k = np.arange(n)
    acc = np.tril(np.ones((n, n))) * h  # a at node i+1
    vel = np.array([[h * h * (i - kk + 0.5) if kk <= i else 0.0 for kk in k] for i in k])
    pos_end = np.array([h**3 * ((n - 1 - kk) ** 2 / 2 + (n - 1 - kk) / 2 + 1 / 6) for kk in k])
    a_ub = np.vstack([acc, -acc, vel, -vel])
    b_ub = np.concatenate([np.full(2 * n, a), np.full(2 * n, v)])
    a_eq = np.vstack([acc[-1], vel[-1], pos_end])
    res = linprog(np.zeros(n), A_ub=a_ub, b_ub=b_ub, A_eq=a_eq, b_eq=[0.0, 0.0, d],
                  bounds=[(-j, j)] * n, method="highs")
    return res.status == 0


@pytest.mark.parametrize("case", [(0.02, 1, 1, 1), (1.0, 10, 0.5, 1), (5.0, 0.5, 10, 1),
                                  (10.0, 2, 1, 2), (math.pi, 1, 1, 1)])
def test_no_shorter_trajectory_exists_lp_bisection(case):
    t_opt = plan_rest_to_rest(*case).duration_s
    assert lp_feasible(t_opt * 1.02, *case)
    assert not lp_feasible(t_opt * 0.98, *case)


def test_dense_sampling_respects_limits_and_reaches_the_target():
    d, v, a, j = random_cases(300, 11)
    for case in zip(d, v, a, j, strict=True):
        tr = plan_rest_to_rest(*case, start_rad=0.3)
        t = np.concatenate([np.linspace(0, tr.duration_s, 3001), tr.switching_times_s])
        p, vel, acc, jerk = tr.sample(t)
        tol = 1 + 1e-9
        assert np.all(np.abs(vel) <= case[1] * tol)
        assert np.all(np.abs(acc) <= case[2] * tol)
        assert np.all(np.abs(jerk) <= case[3] * tol)
        assert np.all(np.isfinite(p))
        pe, ve, ae, je = tr.sample(np.array([tr.duration_s, tr.duration_s + 1.0]))
        np.testing.assert_array_equal(pe, [0.3 + case[0]] * 2)
        np.testing.assert_array_equal(np.concatenate([ve, ae, je]), 0.0)
        # the position reached by integrating the phases matches the target
        end_state = tr._phase_start_states()[-1]
        assert end_state[0] == pytest.approx(0.3 + case[0], rel=1e-9, abs=1e-12)
        assert abs(end_state[1]) <= 1e-9 * case[1] and abs(end_state[2]) <= 1e-9 * case[2]
        # monotone in the direction of motion
        assert np.all(np.sign(case[0]) * np.diff(p[:3001]) >= -1e-15)


def test_negative_moves_mirror_and_zero_moves_are_empty():
    pos = plan_rest_to_rest(2.0, 1.0, 1.0, 1.0)
    neg = plan_rest_to_rest(-2.0, 1.0, 1.0, 1.0)
    assert neg.duration_s == pos.duration_s and neg.profile == pos.profile
    t = np.linspace(0, pos.duration_s, 101)
    np.testing.assert_allclose(neg.sample(t)[0], -pos.sample(t)[0], atol=1e-15)
    zero = plan_rest_to_rest(0.0, 1.0, 1.0, 1.0, start_rad=1.5)
    assert zero.duration_s == 0.0
    p, v, _, _ = zero.sample(np.array([0.0, 1.0]))
    np.testing.assert_array_equal(p, [1.5, 1.5])
    np.testing.assert_array_equal(v, [0.0, 0.0])


def test_batch_form_agrees_with_single_plans():
    d, v, a, j = random_cases(200, 5)
    dur, prof = plan_durations(d, v, a, j)
    for i in range(200):
        tr = plan_rest_to_rest(d[i], v[i], a[i], j[i])
        assert dur[i] == pytest.approx(tr.duration_s, rel=1e-15)
        assert prof[i] == tr.profile
    assert plan_durations(0.0, 1, 1, 1)[0] == 0.0


def test_sampling_is_vectorised_over_shapes():
    tr = plan_rest_to_rest(1.0, 1.0, 1.0, 1.0)
    p, v, a, j = tr.sample(np.zeros((3, 4)))
    assert p.shape == v.shape == a.shape == j.shape == (3, 4)


@pytest.mark.parametrize("bad", [0.0, -1.0, math.nan, math.inf])
@pytest.mark.parametrize("name", ["v_max", "a_max", "j_max"])
def test_invalid_limits_name_the_limit(name, bad):
    kwargs = {"v_max": 1.0, "a_max": 1.0, "j_max": 1.0, name: bad}
    with pytest.raises(ValueError, match=name):
        plan_rest_to_rest(1.0, **kwargs)
    with pytest.raises(ValueError, match=name):
        plan_durations([1.0, 2.0], **kwargs)


def test_invalid_distance_rejected():
    with pytest.raises(ValueError, match="distance_rad must be finite"):
        plan_rest_to_rest(math.nan, 1, 1, 1)


def test_replanning_from_part_way_keeps_the_remaining_time():
    d, v, a, j = random_cases(60, 3)
    rng = np.random.default_rng(0)
    for case in zip(d, v, a, j, strict=True):
        tr = plan_rest_to_rest(*case)
        t0 = rng.uniform(0, tr.duration_s)
        p, vel, acc, _ = tr.sample(np.array(t0))
        online = plan_to_rest(float(p), float(vel), float(acc), case[0], *case[1:])
        # near rest the remaining time goes as the cube root of the remaining distance, so a
        # rounding error δp of the sampled position moves it by up to ~(δp/JC)^(1/3)
        dp = 1e-15 * max(abs(case[0]), 1.0)
        tol = 4 * (dp / case[3]) ** (1 / 3) + 1e-9
        assert online.duration_s == pytest.approx(tr.duration_s - t0, rel=1e-6, abs=tol)


def integrate_phases(p, v, a, durations, jerks):
    """The state reached by integrating constant-jerk phases exactly (independent of sample(),
    which forces the target once t ≥ T)."""
    for dt, jk in zip(durations, jerks, strict=True):
        p, v, a = (p + v * dt + a * dt * dt / 2 + jk * dt**3 / 6, v + a * dt + jk * dt * dt / 2,
                   a + jk * dt)
    return p, v, a


def test_replanning_from_a_fast_state_brakes_and_stops_at_the_target():
    online = plan_to_rest(0.0, 2.0, 0.5, 1.0, 1.0, 1.0, 1.0)  # starts above VC
    p_end, v_end, a_end = integrate_phases(0.0, 2.0, 0.5, online.phase_durations_s,
                                           online.phase_jerks)
    assert p_end == pytest.approx(1.0, abs=1e-9)
    assert abs(v_end) < 1e-9 and abs(a_end) < 1e-9
    assert sum(online.phase_durations_s) == pytest.approx(online.duration_s, rel=1e-12)
    # just before the end (where sample() does not clamp yet) the arm is at the target
    pb, vb, ab, _ = online.sample(np.array([online.duration_s * (1 - 1e-9)]))
    assert abs(ab[0]) < 1e-6
    assert pb[0] == pytest.approx(1.0, abs=1e-8) and abs(vb[0]) < 1e-8
    t = np.linspace(0, online.duration_s, 2001)
    _, v, a, j = online.sample(t)
    assert np.all(np.abs(j) <= 1.0 + 1e-12)
    after_brake = t > online.phase_durations_s[0] + online.phase_durations_s[1]
    assert np.all(np.abs(v[after_brake]) <= 1.0 + 1e-9)
    # the sampled jerk integrates to the sampled acceleration
    dt = t[1] - t[0]  # left-rectangle sums are off by ≤ J·dt per jerk switch
    np.testing.assert_allclose(np.cumsum(j[:-1] * np.diff(t)) + 0.5, a[1:], atol=4 * dt)


def test_replanning_validates():
    with pytest.raises(ValueError, match="velocity_rad_s must be finite"):
        plan_to_rest(0.0, math.nan, 0.0, 1.0, 1.0, 1.0, 1.0)
    with pytest.raises(ValueError, match="j_max must be > 0"):
        plan_to_rest(0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 0.0)


def test_plan_stop_brakes_time_optimally_to_rest():
    from vsl.replanning import plan_stop

    stop = plan_stop(1.0, 1.0, 0.0, 1.0, 1.0, 1.0)
    # from v = VC at a = 0 with AC = JC = 1: the mirror of a rest-to-VC ramp, 2 s over 1 rad
    assert stop.duration_s == pytest.approx(2.0, rel=1e-9)
    p_end, v_end, a_end = integrate_phases(1.0, 1.0, 0.0, stop.phase_durations_s,
                                           stop.phase_jerks)
    assert p_end == pytest.approx(2.0, abs=1e-9) and abs(v_end) < 1e-9 and abs(a_end) < 1e-9
    assert stop.target_rad == pytest.approx(p_end, abs=1e-9)
    p, v, a, _ = stop.sample(np.linspace(0, stop.duration_s * (1 - 1e-9), 101))
    assert np.all(np.diff(p) >= -1e-12) and abs(v[-1]) < 1e-8 and abs(a[-1]) < 1e-8
    with pytest.raises(ValueError, match="velocity_rad_s must be finite"):
        plan_stop(0.0, math.inf, 0.0, 1.0, 1.0, 1.0)


@pytest.mark.parametrize("limits", [(1.0, 5e-324, 1.0), (1.0, 1.0, 5e-324), (5e-324, 1.0, 1.0)])
def test_subnormal_limits_are_refused_not_crashed(limits):
    """Found by fuzzing the API: squares of subnormal limits underflow to 0."""
    with pytest.raises(ValueError, match="too small to plan"):
        plan_rest_to_rest(math.pi, *limits)
    with pytest.raises(ValueError, match="too small to plan"):
        plan_durations(np.array([1.0, math.pi]), limits[0], limits[1], limits[2])


@pytest.mark.safety
def test_sampling_at_ascending_times_is_the_general_sampling_bit_for_bit():
    """A run's cycles (ascending times) are sampled phase by phase; the same times in another
    order take the general path: both give the same bits (signs of zero included), over
    seeded random moves and times before, inside, at the switching times of and after each."""
    rng = np.random.default_rng(8)
    checked = 0
    for case in range(400):
        d = float(rng.choice([rng.uniform(-10, 10), 0.0, rng.uniform(-1e-3, 1e-3)]))
        v, a, j = (float(10 ** rng.uniform(-2, 1.3)) for _ in range(3))
        traj = plan_rest_to_rest(d, v, a, j, start_rad=float(rng.uniform(-1, 1)))
        end = traj.duration_s
        n = int(rng.integers(2, 2000))
        t = [np.arange(n) / 2000.0, np.sort(rng.uniform(-0.2 * end - 0.1, 1.2 * end + 0.1, n)),
             np.sort(np.concatenate([traj.switching_times_s, rng.uniform(0, end, n),
                                     [0.0, 0.0, end, end]]))][case % 3]
        shuffled = rng.permutation(t.size)
        back = np.argsort(shuffled)
        for ascending, general in zip(traj.sample(t), traj.sample(t[shuffled]), strict=True):
            np.testing.assert_array_equal(ascending, general[back])
            np.testing.assert_array_equal(np.signbit(ascending), np.signbit(general[back]))
        checked += 1
    assert checked == 400
