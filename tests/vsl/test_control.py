"""Controllers: exact linearisation, ESO convergence and the stability of the discrete observer."""

import math
from dataclasses import replace

import numpy as np
import pytest

from vsl.control import Controller, ControllerGains, eso_matrices, feedback_linearizing_torque
from vsl.model import forward_dynamics, mass_matrix
from vsl.params import RigParams
from vsl.sim import Imperfections, MotionExperiment, simulate_motion

P = RigParams()
DT = 1 / 2000


def test_feedback_linearisation_gives_the_commanded_hub_acceleration():
    rng = np.random.default_rng(1)
    n = 300
    q = np.column_stack([rng.uniform(-3, 3, n), rng.uniform(-0.2, 0.2, n)])
    qd = rng.normal(0, 2, (n, 2))
    k_l = rng.uniform(140, 3900, n)
    v = rng.normal(0, 5, n)
    tau = feedback_linearizing_torque(P, q, qd, k_l, v)
    np.testing.assert_allclose(forward_dynamics(P, q, qd, tau, k_l)[:, 0], v, rtol=1e-10,
                               atol=1e-10)


def test_continuous_observer_poles_are_the_papers():
    """The observer the code builds (its default gains, and A − LC recovered from the Euler
    form Φ = I + dt (A − LC)) has the paper's poles −2000 and −500 ± 866j rad/s."""
    dt = 1e-4
    phi, gam = eso_matrices(ControllerGains().eso_gains, dt, "euler")
    a_cl = (phi - np.eye(3)) / dt
    poles = np.sort_complex(np.linalg.eigvals(a_cl))
    expected = np.sort_complex(np.array([-2000, -500 + 500j * math.sqrt(3),
                                         -500 - 500j * math.sqrt(3)]))
    np.testing.assert_allclose(poles, expected, rtol=1e-9)
    # and the gain it feeds the measurement with is L itself
    np.testing.assert_allclose(gam[:, 1] / dt, [3000.0, 3e6, 2e9], rtol=1e-12)


def test_pole_mapped_observer_has_the_mapped_poles():
    phi, _ = eso_matrices((3000.0, 3e6, 2e9), DT, "pole_mapped")
    z = np.sort_complex(np.linalg.eigvals(phi))
    expected = np.sort_complex(np.exp(DT * np.array([-2000, -500 + 866.0254037844386j,
                                                     -500 - 866.0254037844386j])))
    np.testing.assert_allclose(z, expected, rtol=1e-6)


def test_forward_euler_observer_is_stable_but_only_just():
    phi, _ = eso_matrices((3000.0, 3e6, 2e9), DT, "euler")
    assert max(abs(np.linalg.eigvals(phi))) == pytest.approx(0.866, abs=0.001)  # NOTES.md


def _pd_eso_loop_radius(method, rate_hz=2000.0, kp=25.0, kd=10.0):
    """Spectral radius of the exact-ZOH double integrator q̈ = v under PD + discrete ESO."""
    h = 1 / rate_hz
    phi, gam = eso_matrices((3000.0, 3e6, 2e9), h, method)
    ap, bp = np.array([[1, h], [0, 1.0]]), np.array([h * h / 2, h])
    gain = np.array([-kp, 0, 0, -kd, -1.0])  # v = −K_P q − K_D x̂2 − x̂3 (state [q, q̇, x̂])
    m = np.zeros((5, 5))
    m[:2, :2] = ap
    m[:2] += np.outer(bp, gain)
    m[2:, 2:] = phi
    m[2:, 0] += gam[:, 1]
    m[2:] += np.outer(gam[:, 0], gain)
    return max(abs(np.linalg.eigvals(m)))


def test_discretisation_choice_decides_closed_loop_stability():
    assert _pd_eso_loop_radius("pole_mapped") < 1
    assert _pd_eso_loop_radius("euler") < 1
    assert _pd_eso_loop_radius("zoh_input") > 1  # holding y over the step destabilises the loop


def test_fl_pd_tracks_to_numerical_precision_on_an_exact_model():
    errors = []
    for rate in (2000.0, 8000.0):
        # an unfiltered backward difference for q̇1, so that only sampling remains
        exp = MotionExperiment(controller="PD", imperfections=Imperfections.none(),
                               control_rate_hz=rate, plant_substeps=2,
                               gains=ControllerGains(derivative_cutoff_hz=1e9))
        errors.append(simulate_motion(exp).metrics.tracking_error_max_rad)
    assert errors[0] < 1e-3
    assert errors[0] / errors[1] > 3  # the residual is the zero-order hold's, O(dt)


def test_eso_estimate_converges_to_a_constant_disturbance():
    tau_d = 0.01
    imp = replace(Imperfections.none(), disturbance_torque_nm=tau_d)
    exp = MotionExperiment(controller="PDESO", target_angle_rad=0.0, settle_s=2.0,
                           stiffness_mode="constant", k_constant_n_per_m=1000.0,
                           imperfections=imp)
    # the zero dynamics (29) are only as damped as the link: damp it so the estimate settles
    damped = replace(P, link_damping_nms_per_rad=0.2)
    r = simulate_motion(exp, damped)
    m = mass_matrix(P, [0.0, 0.0])
    m_bar = m[0, 0] - m[0, 1] ** 2 / m[1, 1]
    # at rest, τ = −τ_d = M̄ v and the ESO balances q̈1 = v + x̂3 = 0: x̂3 = τ_d / M̄
    assert r.disturbance_estimate_rad_s2[-1] == pytest.approx(tau_d / m_bar, rel=1e-4)
    assert abs(r.q1_rad[-1]) < 1e-6
    # PD alone leaves the error τ_d / (M̄ K_P)
    pd = simulate_motion(replace(exp, controller="PD"), damped)
    assert abs(pd.q1_rad[-1]) == pytest.approx(tau_d / (m_bar * 25.0), rel=1e-3)


def test_controller_object_steps_and_resets():
    ctl = Controller("PDESO")
    taus = [ctl.step(0.0, 0.0, 1000.0, 0.01, 0.0, 0.0) for _ in range(50)]
    assert taus[0] > 0  # behind the reference: push forward
    assert ctl.disturbance_estimate != 0.0
    ctl.reset()
    assert ctl.disturbance_estimate == 0.0
    assert abs(ctl.step(0.0, 0.0, 1000.0, 0.0, 0.0, 0.0)) < 1e-12


def test_torque_is_saturated_at_the_limit():
    ctl = Controller("PD")
    assert ctl.step(0.0, 0.0, 1000.0, 100.0, 0.0, 0.0) == P.motor_torque_limit_nm


@pytest.mark.parametrize(
    ("kwargs", "needle"),
    [
        ({"kp": -1.0}, "kp must be > 0"),
        ({"kd": math.nan}, "kd must be finite"),
        ({"alpha1": -1.0}, "alpha1 must be > -1"),
        ({"alpha2": 0.0}, "alpha2 must be > 0"),
        ({"eso_gains": (1.0, 2.0)}, "eso_gains must have 3 entries"),
        ({"eso_gains": (1.0, -2.0, 3.0)}, r"eso_gains\[1\] must be > 0"),
        ({"eso_discretization": "tustin"}, "eso_discretization must be"),
    ],
)
def test_gains_validate(kwargs, needle):
    with pytest.raises(ValueError, match=needle):
        ControllerGains(**kwargs)


def test_controller_validates_kind_rate_and_inputs():
    with pytest.raises(ValueError, match="controller must be one of"):
        Controller("PID")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="rate_hz must be > 0"):
        Controller("PD", rate_hz=0.0)
    with pytest.raises(ValueError, match="q1_rad must be finite"):
        Controller("PD").step(math.nan, 0.0, 1000.0, 0.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="k_link_n_per_m must be > 0"):
        Controller("PD").step(0.0, 0.0, -1.0, 0.0, 0.0, 0.0)


def _rest_error(slow_manifold, tau_d=0.01):
    imp = replace(Imperfections.none(), disturbance_torque_nm=tau_d)
    exp = MotionExperiment(controller="PDESODF", target_angle_rad=0.0, settle_s=3.0,
                           stiffness_mode="constant", k_constant_n_per_m=1000.0,
                           imperfections=imp, gains=ControllerGains(slow_manifold=slow_manifold))
    return abs(float(simulate_motion(exp, replace(P, link_damping_nms_per_rad=0.2)).q1_rad[-1]))


def test_deflection_feedback_as_printed_leaves_a_disturbance_error():
    # eq. (52) with v̄ alone makes u_s = α1 v̄ at rest, so v = (1+α1) v̄ and with q̈1 = v + d = 0,
    # x̂3 = d: K_P e = −α1 d / (1 + α1), d = τ_d / M̄
    m = mass_matrix(P, [0.0, 0.0])
    m_bar = m[0, 0] - m[0, 1] ** 2 / m[1, 1]
    expected = 0.5 / 1.5 * 0.01 / (m_bar * 25.0)
    assert _rest_error("paper") == pytest.approx(expected, rel=1e-3)
    assert _rest_error("with_disturbance") < 1e-6


def test_controllers_do_not_share_their_observer_matrices():
    """The discretised ESO is remembered across controllers built with the same gains and
    rate; each controller holds its own copy, equal to a fresh computation."""
    from vsl.control import controller_config
    from vsl.params import RigParams

    gains = ControllerGains()
    first = controller_config("PDESO", gains, RigParams(), 2000.0)
    first.phi[0, 0] = 99.0
    second = controller_config("PDESO", gains, RigParams(), 2000.0)
    phi, gam = eso_matrices(gains.eso_gains, 1.0 / 2000.0, gains.eso_discretization)
    np.testing.assert_array_equal(second.phi, phi)
    np.testing.assert_array_equal(second.gamma, gam)
