"""vsl.identify with ``method="output_error"`` (issue 23, item 1): the open-loop plant on the
recorded torque is not biased by what the controller (an ESO) did with the sensors' noise.

Oracles: the truth the runs were simulated with (payload −20 %, link damping ×0.7, Coulomb
friction ×2, as in the issue), the sensors' stated noise, and — for the open-loop kernel — the
closed-loop simulator's own states and the plant's energy.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from tests.vsl.test_identify import IMP, NOMINAL
from vsl import InvalidParameter
from vsl import _kernels as k
from vsl._oe_kernel import open_loop_windows
from vsl.excitation import Excitation
from vsl.experiment import plant_config, prepare_motion
from vsl.identification import LACK_OF_FIT_RATIO
from vsl.identify import identify
from vsl.model import model_coefficients
from vsl.sensors import SensorNoise, measure
from vsl.sim import CHANNELS, MotionExperiment, MotionResult, simulate_motion

TRUTH_P = replace(NOMINAL, payload_mass_kg=0.8 * NOMINAL.payload_mass_kg,
                  link_damping_nms_per_rad=0.7 * NOMINAL.link_damping_nms_per_rad)
TRUTH_I = replace(IMP, coulomb_friction_nm=2.0 * IMP.coulomb_friction_nm)
TRUTH = {"payload_mass_kg": TRUTH_P.payload_mass_kg,
         "link_damping_nms_per_rad": TRUTH_P.link_damping_nms_per_rad,
         "coulomb_friction_nm": TRUTH_I.coulomb_friction_nm,
         "viscous_friction_nms_per_rad": TRUTH_I.viscous_friction_nms_per_rad}


def excite(controller: str, levels: tuple[float, ...], multisine_s: float,
           seed: int) -> list[MotionResult]:
    """Excitation runs on the hidden rig, its controller built on the nominal model."""
    runs = []
    for i, level in enumerate(levels):
        exp = MotionExperiment(
            controller=controller,  # type: ignore[arg-type]
            excitation=Excitation(stiffness_levels_n_per_m=(level,), multisine_s=multisine_s,
                                  rest_s=0.3),
            v_max_rad_s=0.7, a_max_rad_s2=20.0, j_max_rad_s3=400.0, settle_s=0.3,
            imperfections=TRUTH_I, seed=seed + i)
        runs.append(measure(simulate_motion(exp, TRUTH_P, controller_params=NOMINAL),
                            SensorNoise(), seed=seed + i))
    return runs


def assert_recovers_the_truth(runs: list[MotionResult], method: str) -> None:
    res = identify(runs, params=NOMINAL, imperfections=IMP, method=method)
    assert res.not_identifiable == {}, res.summary()
    for name, value in TRUTH.items():
        assert abs(res.estimates[name] / value - 1) < 0.03, (method, name, res.summary())
    assert res.lack_of_fit is False, res.summary()
    for c in res.channels:  # every residual within 2× its stated sensor noise
        ratio = res.residual_rms[c] / res.noise_sigma[c]
        assert ratio <= LACK_OF_FIT_RATIO, (method, c, ratio, res.summary())
    if method == "output_error":
        for name, value in TRUTH.items():  # the error bars cover the truth
            assert abs(res.estimates[name] - value) < 4.0 * res.stderr[name], res.summary()
        for c in res.channels:  # and what is left is the noise, no more
            ratio = res.noise_ratio[c]
            assert ratio is not None and 0.8 < ratio < 1.25, (c, ratio)


@pytest.mark.parametrize("controller", ["PD", "PDESO", "PDESODF"])
def test_output_error_recovers_the_truth_under_every_controller(controller: str) -> None:
    runs = excite(controller, (300.0, 1200.0, 3900.0), multisine_s=1.5, seed=40)
    assert_recovers_the_truth(runs, "output_error")


@pytest.fixture(scope="module")
def esodf_runs() -> list[MotionResult]:
    return excite("PDESODF", (300.0, 1200.0, 3900.0), multisine_s=1.5, seed=40)


def test_the_closed_loop_fit_is_biased_under_the_eso(esodf_runs) -> None:
    """The limit that output error removes: re-simulating the PDESODF loop with an ideal
    encoder misses what the encoder's steps did through the ESO, and the estimates move."""
    with pytest.raises(AssertionError):
        assert_recovers_the_truth(esodf_runs, "closed_loop")


def test_the_torque_is_the_input_not_a_compared_channel(esodf_runs) -> None:
    res = identify(esodf_runs[:1], fit=("coulomb_friction_nm", "nominal_payload_scale",
                                        "pressure_lag_s"), method="output_error")
    assert res.method == "output_error"
    assert res.channels == ("q1_rad", "q1_dot_rad_s", "tip_deflection_m")
    # the controller's belief never enters the open-loop plant, and a constant stiffness
    # never moves the regulator: neither changes any channel
    assert set(res.not_identifiable) == {"nominal_payload_scale", "pressure_lag_s"}
    with pytest.raises(InvalidParameter) as err:
        identify(esodf_runs[:1], method="output_error", channels=("q1_rad", "torque_nm"))
    assert err.value.name == "channels" and "input" in str(err.value)
    with pytest.raises(InvalidParameter) as err:
        identify(esodf_runs[:1], method="output_error", window_s=0.001)
    assert err.value.name == "window_s"
    with pytest.raises(InvalidParameter) as err:
        identify(esodf_runs[:1], method="open_loop")
    assert err.value.name == "method"


def test_the_open_loop_plant_replays_the_closed_loop_from_its_recorded_torque() -> None:
    """Two computations of one trajectory: the closed loop, and the open-loop plant driven by
    the torque the closed loop recorded (one window from rest, the same pressure schedule)."""
    exp = MotionExperiment(controller="PDESODF", settle_s=0.2, seed=3,
                           imperfections=replace(IMP, pressure_lag_s=0.05))
    run = simulate_motion(exp, NOMINAL)
    setup = prepare_motion(exp, NOMINAL)
    data = np.asarray(run.data, dtype=np.float64)
    out = np.empty((data.shape[0], 4))
    open_loop_windows(plant_config(exp, NOMINAL), np.ascontiguousarray(data[:, 6]),
                      setup.pressure_command_pa, setup.initial_pressure_pa,
                      np.array([0], dtype=np.int64), np.zeros((1, 4)), out)
    for col, name in ((0, "q1_rad"), (1, "q2_rad"), (2, "q1_dot_rad_s")):
        assert np.max(np.abs(out[:, col] - data[:, CHANNELS.index(name)])) < 1e-6, name
    assert CHANNELS[6] == "torque_nm"


def _energy_drift(substeps: int) -> list[float]:
    p = replace(NOMINAL, link_damping_nms_per_rad=0.0)
    exp = MotionExperiment(plant_substeps=substeps, imperfections=replace(
        IMP, coulomb_friction_nm=0.0, viscous_friction_nms_per_rad=0.0, pressure_lag_s=0.0))
    n, starts = 4000, np.array([0, 1500, 2600], dtype=np.int64)
    x0 = np.array([[0.0, 0.02, 0.5, 0.0], [1.0, -0.01, -0.3, 0.4], [0.2, 0.0, 0.0, 1.0]])
    out = np.empty((n, 4))
    open_loop_windows(plant_config(exp, p), np.zeros(n), np.full(n, 20_000.0), 20_000.0,
                      starts, x0, out)
    coeffs, k_link = model_coefficients(p), float(k.link_stiffness.py_func(20_000.0))
    e = k.energy.py_func(coeffs, out[:, 1], out[:, 2], out[:, 3], k_link)
    drift = []
    for w, a in enumerate(starts):
        b = starts[w + 1] if w + 1 < len(starts) else n
        assert np.array_equal(out[a], x0[w])  # each window starts where it is told to
        drift.append(float(np.max(np.abs(e[a:b] / e[a] - 1))))
    return drift


def test_the_open_loop_plant_keeps_its_energy_and_restarts_each_window() -> None:
    """Frictionless, undamped, no torque, constant stiffness: the energy of eqs. (7), (9)
    is constant in every window up to RK4's error, which falls as h⁴ or faster."""
    coarse, fine = _energy_drift(2), _energy_drift(4)
    for c, f in zip(coarse, fine, strict=True):
        assert f < 1e-6 and c / f > 16.0, (c, f)


@pytest.mark.slow
@pytest.mark.parametrize("controller", ["PD", "PDESO", "PDESODF"])
def test_output_error_on_the_issues_five_runs(controller: str) -> None:
    """The issue's case at full size: five 6.5 s runs at 300–3900 N/m."""
    runs = excite(controller, (300.0, 600.0, 1200.0, 2400.0, 3900.0), multisine_s=2.0,
                  seed=0)
    assert_recovers_the_truth(runs, "output_error")
