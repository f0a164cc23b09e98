"""Closed-loop simulation of the paper's motion test (§4.2) with a realistic, imperfect plant.

A run is described and prepared in :mod:`vsl.experiment` and advanced by
:class:`vsl.stepper.MotionStepper`; this module runs it to the end and summarises it. The
reference comes from :mod:`vsl.planning`; the stiffness is scheduled from the planned speed
(eq. 88), turned into a pressure command by inverting eq. (18), and reached through a first-order
regulator lag. The controller (:mod:`vsl.control`) runs at the control rate with zero-order hold
on nominal parameters; the plant (:mod:`vsl.model` plus motor friction) is integrated by RK4 with
``plant_substeps`` steps per control cycle. Sensors: a quantised encoder on q1, strain gauges
giving the tip deflection with Gaussian noise, and the pressure transducer.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from concurrent.futures import Executor
from dataclasses import dataclass
from typing import Any, Literal, overload

import numpy as np
from numpy.typing import NDArray

from vsl import _sim_kernel as sk
from vsl._parallel import parallel_map
from vsl._validate import InvalidParameter
from vsl.experiment import (
    MotionExperiment,
    MotionSetup,
    Reference,
    gauge_noise,
    plant_config,
    prepare_motion,
    pressure_schedule,
)
from vsl.imperfections import Imperfections
from vsl.params import RigParams
from vsl.stepper import MotionStepper

__all__ = [  # the experiment's names too: ``from vsl.sim import MotionExperiment`` still works
    "CHANNELS",
    "Imperfections",
    "MotionExperiment",
    "MotionMetrics",
    "MotionResult",
    "MotionSetup",
    "Reference",
    "gauge_noise",
    "motion_metrics",
    "plant_config",
    "prepare_motion",
    "pressure_schedule",
    "simulate_many",
    "simulate_motion",
    "simulate_motion_samples",
]

CHANNELS: tuple[str, ...] = tuple(sk.MOTION_RECORD.names or ())
"""Names (with units) of the recorded channels, in the order of ``MotionResult.data`` columns."""


@dataclass(frozen=True)
class MotionMetrics:
    """Summary figures of a motion run."""

    tracking_error_max_rad: float
    """max |q1 − q_d| over the run [rad]."""
    tracking_error_rms_rad: float
    """RMS of q1 − q_d over the run [rad]."""
    final_error_rad: float
    """|q1 − q_d| at the end of the run [rad]."""
    tip_deflection_rms_mm: float
    """ψ of eq. (89) over the whole run [mm]."""
    tip_deflection_max_mm: float
    """max |δ_t| [mm]."""
    peak_speed_rad_s: float
    """max |q̇1| [rad/s], to compare with VC."""
    peak_torque_nm: float
    """max |τ| [N·m]."""
    planned_duration_s: float
    """Duration of the planned trajectory [s]."""


@dataclass(frozen=True)
class MotionResult:
    """A simulated motion run: the samples at the control rate and the summary metrics.

    ``data`` has one row per control cycle and the columns of :data:`CHANNELS`, stored as
    float32 (metrics are computed in float64 before the cast).
    """

    experiment: MotionExperiment
    trajectory: Reference
    sample_rate_hz: float
    data: NDArray[np.float32]
    metrics: MotionMetrics
    controller_params: RigParams | None = None
    """The model the controller was built on, before the experiment's nominal-error factors
    (``None``: the plant's own parameters, as :func:`simulate_motion` does by default).
    :func:`vsl.identify.identify` keeps this controller while it varies the plant."""

    @property
    def t(self) -> NDArray[np.float64]:
        """Sample times [s]."""
        return np.arange(self.data.shape[0]) / self.sample_rate_hz

    def __getattr__(self, name: str) -> NDArray[np.float32]:
        if name in CHANNELS:
            return self.data[:, CHANNELS.index(name)]
        raise AttributeError(name)

    @property
    def nbytes(self) -> int:
        """Memory held by the samples [bytes]."""
        return int(self.data.nbytes)


def simulate_motion(experiment: MotionExperiment | None = None,
                    params: RigParams | None = None, *,
                    controller_params: RigParams | None = None) -> MotionResult:
    """Simulate one motion test on the plant ``params`` (default: the paper's rig).

    The controller believes ``controller_params`` (default: ``params``) scaled by the
    experiment's nominal-error factors; pass the lab's model here to simulate a rig whose true
    parameters differ from what its controller was built on.
    """
    exp = MotionExperiment() if experiment is None else experiment
    params = RigParams() if params is None else params
    ctl = params if controller_params is None else controller_params
    traj, out = simulate_motion_samples(exp, params, controller_params=ctl)
    return MotionResult(exp, traj, exp.control_rate_hz, out.astype(np.float32),
                        motion_metrics(out, traj), controller_params=ctl)


def simulate_motion_samples(
    exp: MotionExperiment, params: RigParams, *, controller_params: RigParams | None = None,
    tip_measurement_m: NDArray[np.float64] | None = None,
) -> tuple[Reference, NDArray[np.float64]]:
    """The planned reference and the float64 samples (columns :data:`CHANNELS`) of a run."""
    stepper = MotionStepper(exp, params, controller_params=controller_params,
                            tip_measurement_m=tip_measurement_m)
    return stepper.trajectory, stepper.run_to_end()


def motion_metrics(out: NDArray[np.float64], traj: Reference) -> MotionMetrics:
    """Metrics of recorded samples (columns :data:`CHANNELS`) of a run planned as ``traj``."""
    if not np.all(np.isfinite(out)):
        raise FloatingPointError("the simulation diverged (non-finite state); "
                                 "lower the gains or raise plant_substeps")
    col = {name: out[:, i] for i, name in enumerate(CHANNELS)}
    err = col["q1_rad"] - col["q1_ref_rad"]
    tip = col["tip_deflection_m"]
    return MotionMetrics(
        tracking_error_max_rad=float(np.max(np.abs(err))),
        tracking_error_rms_rad=float(np.sqrt(np.mean(err**2))),
        final_error_rad=float(abs(err[-1])),
        tip_deflection_rms_mm=float(np.sqrt(np.mean(tip**2))) * 1e3,  # eq. (89)
        tip_deflection_max_mm=float(np.max(np.abs(tip))) * 1e3,
        peak_speed_rad_s=float(np.max(np.abs(col["q1_dot_rad_s"]))),
        peak_torque_nm=float(np.max(np.abs(col["torque_nm"]))),
        planned_duration_s=traj.duration_s,
    )


def _simulate_pair(args: tuple[MotionExperiment, RigParams]) -> MotionResult:
    return simulate_motion(*args)


def _simulate_metrics(args: tuple[MotionExperiment, RigParams]) -> MotionMetrics:
    traj, out = simulate_motion_samples(*args)
    return motion_metrics(out, traj)


@overload
def simulate_many(experiments: Sequence[MotionExperiment], *, params: RigParams | None = ...,
                  workers: int | None = ..., executor: Executor | None = ...,
                  metrics_only: Literal[False] = ...) -> list[MotionResult]: ...
@overload
def simulate_many(experiments: Sequence[MotionExperiment], *, params: RigParams | None = ...,
                  workers: int | None = ..., executor: Executor | None = ...,
                  metrics_only: Literal[True]) -> list[MotionMetrics]: ...
def simulate_many(
    experiments: Sequence[MotionExperiment],
    *,
    params: RigParams | None = None,
    workers: int | None = None,
    executor: Executor | None = None,
    metrics_only: bool = False,
) -> list[MotionResult] | list[MotionMetrics]:
    """Simulate a sweep of motion experiments in parallel; results keep the input order.

    Parameters
    ----------
    experiments : sequence of MotionExperiment
    params : RigParams, optional
        The plant for every run (default: the paper's rig).
    workers : int, optional
        Local worker processes; default ``os.cpu_count()``. ``1`` runs in this process (as
        does any call from a daemonic process, e.g. inside a Dask worker).
    executor : concurrent.futures.Executor, optional
        Where to run instead of a local pool, e.g. ``distributed.Client(...).get_executor()``
        for a Dask cluster. Runs travel in batches.
    metrics_only : bool
        Return each run's :class:`MotionMetrics` only, without its samples (a few hundred
        bytes per run instead of ~0.5 MB).
    """
    params = RigParams() if params is None else params
    exps = list(experiments)
    for i, e in enumerate(exps):
        if not isinstance(e, MotionExperiment):
            raise InvalidParameter(
                "experiments",
                f"experiments[{i}] must be a MotionExperiment, got {type(e).__name__}")
    fn: Callable[[tuple[MotionExperiment, RigParams]], Any] = (
        _simulate_metrics if metrics_only else _simulate_pair)
    return parallel_map(fn, [(e, params) for e in exps], workers, executor)
