"""Linear stability of the sampled closed loop, and agreement with the nonlinear simulation."""

from dataclasses import replace

import numpy as np
import pytest

from vsl.control import ControllerGains
from vsl.sim import Imperfections, MotionExperiment, simulate_motion
from vsl.stability import closed_loop_spectral_radius

K_RANGE = (165.5, 1000.0, 2000.0, 3000.0, 3900.0)
PAPER_LAW = ControllerGains(slow_manifold="paper")


@pytest.mark.parametrize("kind", ["PD", "PDESO", "PDESODF"])
def test_controllers_are_stable_over_the_stiffness_range_at_2_khz(kind):
    assert max(closed_loop_spectral_radius(kind, k) for k in K_RANGE) < 1


def test_deflection_feedback_as_printed_is_unstable_when_stiff_at_2_khz():
    assert closed_loop_spectral_radius("PDESODF", 3900.0, gains=PAPER_LAW) > 1
    assert closed_loop_spectral_radius("PDESODF", 1000.0, gains=PAPER_LAW) < 1
    assert closed_loop_spectral_radius("PDESODF", 3900.0, 10_000.0, gains=PAPER_LAW) < 1


@pytest.mark.parametrize(("gains", "unstable"), [(PAPER_LAW, True), (ControllerGains(), False)])
def test_the_nonlinear_simulation_agrees_with_the_linear_analysis(gains, unstable):
    # hold still at the stiffest link with a tiny initial offset: growth iff radius > 1
    imp = replace(Imperfections.none(), disturbance_torque_nm=1e-6)
    exp = MotionExperiment(controller="PDESODF", target_angle_rad=0.0, settle_s=4.0,
                           stiffness_mode="constant", k_constant_n_per_m=3900.0,
                           imperfections=imp, gains=gains)
    q2 = np.abs(np.asarray(simulate_motion(exp).q2_rad, float))
    n = q2.size // 4
    late, early = q2[-n:].max(), q2[n:2 * n].max()
    assert (late > 10 * early) == unstable


def test_validates_stiffness():
    with pytest.raises(ValueError, match="k_link_n_per_m must be > 0"):
        closed_loop_spectral_radius("PD", 0.0)
