"""Identify the rig's parameters from its recorded runs (beyond the paper).

:func:`identify` re-simulates every run's commands (the same reference, stiffness schedule and
controller, the controller still built on the model it ran with) on a candidate plant and
minimises, with ``scipy.optimize.least_squares``, the misfit of the measured channels: hub angle
and velocity, motor torque and tip deflection. Each channel is weighted by the inverse of its
noise level, estimated from the residuals themselves (a first fit weights by the signal's
spread, a second by the first fit's residual RMS per channel), so that no channel's units
decide the result.

Standard errors come from the Jacobian at the solution with a heteroscedasticity-and-
autocorrelation-consistent (Newey–West, Bartlett kernel) covariance, because the residuals of a
closed-loop run are not white: the sensor noise the controller saw on the rig drives the arm
for a few hundred samples. A parameter the runs cannot determine — its column of the Jacobian
vanishes, or it lies in the Jacobian's numerical null space with others — is reported as not
identifiable (with the reason), never returned as a confident number.

The re-simulated controller reads the run's *recorded* tip deflection (the strain-gauge signal
the rig's controller read), so the noise the controller fed back on the rig is fed back the same
way, instead of leaving a bias the errors would not cover; its encoder is ideal (the recorded
hub angle carries the encoder's steps). The controller on the rig read
the encoder's steps, which the ideal encoder of the fit cannot reproduce: that systematic
error is estimated by a linearised parametric bootstrap (the runs re-simulated with the
encoder's counts at random offsets) and added to the covariance.

Every result carries a lack-of-fit verdict (:func:`vsl.identification.fit_verdict`): per
channel, RMS(measured − model) / σ > 2 ⇒ lack of fit, with σ the sensors' stated noise
(:class:`~vsl.sensors.SensorNoise`, each run's gauge noise) combined with what the encoder's
steps did through the closed loop (the same bootstrap's RMS change of each channel). Tight
standard errors say nothing when the model cannot fit; the verdict says when it cannot.

Runs stopped by the speed supervisor cannot be re-simulated (their reference
changed during the run) and are refused.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from functools import partial
from typing import Any

import numpy as np
from numpy.typing import NDArray

from vsl._fitparams import (
    ZERO_SCALES,
    bounds,
    owner,
    relative_stage,
    start_value,
    with_values,
)
from vsl._fitstats import blocks_of, hac_covariance, null_space_names
from vsl._validate import InvalidParameter
from vsl.identification import (
    CONTROLLER_FIELDS,
    DEFAULT_FIT,
    MEASURED_CHANNELS,
    SENSOR_FIELDS,
    Identification,
    fit_verdict,
    sensor_noise,
)
from vsl.output_error import DEFAULT_WINDOW_S, OE_CHANNELS, identify_output_error
from vsl.params import RigParams
from vsl.sensors import SensorNoise
from vsl.sim import CHANNELS, Imperfections, MotionResult
from vsl.stepper import MotionStepper

FloatArray = NDArray[np.float64]
__all__ = ["CONTROLLER_FIELDS", "DEFAULT_FIT", "MEASURED_CHANNELS", "SENSOR_FIELDS",
           "Identification", "identify", "resimulate"]

@dataclass
class _Problem:
    runs: list[MotionResult]
    names: list[str]
    params: RigParams
    imperfections: Imperfections
    channels: tuple[str, ...]
    start: FloatArray
    scale: FloatArray
    lower: FloatArray
    upper: FloatArray
    measured: list[FloatArray]
    progress: Callable[[int, float], None] | None
    evaluations: int = 0

    def models(self, theta: FloatArray) -> tuple[RigParams, Imperfections]:
        return with_values(self.names, theta, self.params, self.imperfections)

    def simulate(self, theta: FloatArray,
                 encoder_offsets: Sequence[float] | None = None) -> list[FloatArray] | None:
        """Model channels of every run for parameters ``theta`` (None: invalid or diverged).

        The controller reads an ideal encoder, unless ``encoder_offsets`` (one per run) ask for
        each run's own encoder with its counts shifted by the offset [rad].
        """
        self.evaluations += 1
        try:
            p, imp = self.models(theta)
        except InvalidParameter:
            return None
        cols = [CHANNELS.index(c) for c in self.channels]
        out = []
        for i, run in enumerate(self.runs):
            data = resimulate(run, p, imp, default_controller=self.params,
                              encoder_offset_rad=None if encoder_offsets is None
                              else encoder_offsets[i])
            if data is None:
                return None
            out.append(data[:, cols])
        return out

    def encoder_effects(self, theta: FloatArray, jac: FloatArray | None, sigma: FloatArray,
                        free: list[int], replicates: int,
                        seed: int) -> tuple[FloatArray, FloatArray]:
        """What the encoder's resolution does, by a linearised parametric bootstrap:
        re-simulate at ``theta`` with the runs' encoders at random count offsets.

        Returns the covariance it adds to the estimates (each change of the residuals mapped
        through the Jacobian's pseudo-inverse; zeros without ``jac``) and, per channel, the RMS
        change of the model's channels [channel units]: the noise the encoder's steps put on
        the recorded channels through the closed loop, which no fit can remove.
        """
        zeros = np.zeros((len(free), len(free)))
        loop = np.zeros(len(self.channels))
        clean = self.simulate(theta) if replicates > 0 else None
        steps = [2 * math.pi / r.experiment.imperfections.encoder_counts_per_rev
                 if r.experiment.imperfections.encoder_counts_per_rev > 0 else 0.0
                 for r in self.runs]
        if clean is None or not any(steps):
            return zeros, loop
        rng = np.random.default_rng(seed)
        pinv = np.linalg.pinv(jac) if jac is not None else None
        deltas, sq, n = [], np.zeros(len(self.channels)), 0
        for _ in range(replicates):
            dithered = self.simulate(theta, [rng.uniform(0.0, st) for st in steps])
            if dithered is None:
                continue
            diff = [d - c for d, c in zip(dithered, clean, strict=True)]
            sq += sum(np.sum(x ** 2, axis=0) for x in diff)
            n += sum(x.shape[0] for x in diff)
            if pinv is not None:
                deltas.append(pinv @ np.concatenate([(x / sigma).ravel() for x in diff]))
        loop = np.sqrt(sq / n) if n else loop
        if not deltas:
            return zeros, loop
        d = np.asarray(deltas)
        return np.asarray(d.T @ d / d.shape[0]), loop

    def residuals(self, theta: FloatArray, sigma: FloatArray) -> FloatArray:
        sim = self.simulate(theta)
        parts = []
        for i, meas in enumerate(self.measured):
            model = sim[i] if sim is not None else meas + 1e3 * sigma  # a wall, not a crash
            parts.append(((model - meas) / sigma).ravel())
        r = np.concatenate(parts)
        if self.progress is not None:
            self.progress(self.evaluations, 0.5 * float(r @ r))
        return r

    def channel_rms(self, theta: FloatArray) -> FloatArray:
        sim = self.simulate(theta)
        if sim is None:
            return np.full(len(self.channels), math.inf)
        sq = sum(np.sum((s - m) ** 2, axis=0) for s, m in zip(sim, self.measured, strict=True))
        n = sum(m.shape[0] for m in self.measured)
        return np.asarray(np.sqrt(sq / n))


def resimulate(run: MotionResult, params: RigParams, imperfections: Imperfections, *,
               default_controller: RigParams | None = None,
               encoder_offset_rad: float | None = None) -> FloatArray | None:
    """The samples (all :data:`vsl.sim.CHANNELS`) the plant ``params``/``imperfections`` gives
    for ``run``'s commands, as :func:`identify` compares them; None if it diverges or its
    length differs from the run's.

    The run keeps its experiment, its controller (``run.controller_params``, else
    ``default_controller``, else ``params``) and its controller's nominal-error factors; the
    controller reads the run's recorded tip deflection and an ideal encoder (or, with
    ``encoder_offset_rad``, the run's encoder with its counts shifted by that offset).
    """
    run_imp = replace(imperfections, encoder_counts_per_rev=0, strain_gauge_noise_m=0.0,
                      **{f: getattr(run.experiment.imperfections, f) for f in CONTROLLER_FIELDS})
    exp = replace(run.experiment, imperfections=run_imp)
    ctl = run.controller_params or default_controller or params
    tip = np.asarray(run.data[:, CHANNELS.index("tip_deflection_m")], dtype=np.float64)
    try:
        stepper = MotionStepper(exp, params, controller_params=ctl, tip_measurement_m=tip)
    except InvalidParameter:
        return None  # the recording is not as long as the run's plan
    counts = run.experiment.imperfections.encoder_counts_per_rev
    if encoder_offset_rad is not None and counts > 0:
        cfg = stepper.setup.plant_config._replace(
            encoder_step_rad=2 * math.pi / counts, encoder_offset_rad=encoder_offset_rad)
        stepper.setup = replace(stepper.setup, plant_config=cfg)
    data = stepper.run_to_end()
    if data.shape[0] != run.data.shape[0] or not np.all(np.isfinite(data)):
        return None
    return data


def identify(
    runs: Sequence[MotionResult],
    fit: Sequence[str] = DEFAULT_FIT,
    params: RigParams | None = None,
    imperfections: Imperfections | None = None,
    *,
    channels: Sequence[str] = MEASURED_CHANNELS,
    max_evaluations: int = 400,
    encoder_replicates: int = 12,
    sensors: SensorNoise | None = None,
    progress: Callable[[int, float], None] | None = None,
    method: str = "closed_loop",
    window_s: float = DEFAULT_WINDOW_S,
) -> Identification:
    """Fit the plant parameters named in ``fit`` to recorded motion (or excitation) runs.

    Parameters
    ----------
    runs : sequence of MotionResult
        Recorded runs; each run's experiment (reference, controller, gains, nominal-error
        factors) and ``controller_params`` (the model its controller was built on; ``None``:
        ``params``) are kept as they were.
    fit : sequence of str
        Fields of :class:`RigParams` or :class:`Imperfections` to identify.
    params, imperfections : optional
        The starting model (default: the nominal rig); fields not fitted stay as given.
    channels : sequence of str
        Recorded channels to match (default: hub angle, hub velocity, torque, tip deflection).
    max_evaluations : int
        Bound on simulations of the whole set per stage of the fit.
    encoder_replicates : int
        Re-simulations with the encoders at random count offsets that estimate what the
        encoder's resolution adds to the standard errors and to the noise the verdict
        allows (0: none; see the module doc).
    sensors : SensorNoise, optional
        The recording sensors' noise (default: ``SensorNoise()``), which the lack-of-fit
        verdict compares the residuals with (:mod:`vsl.identification`).
    progress : callable, optional
        Called as ``progress(evaluations, cost)`` after every simulation of the set.
    method : {"closed_loop", "output_error"}
        ``closed_loop`` re-simulates each run's controller (this module's doc);
        ``output_error`` drives the open-loop plant with the recorded torque over windows of
        ``window_s`` [s] whose initial states are fitted too (:mod:`vsl.output_error`): it is
        not biased by what the controller did with the sensors' noise (an ESO's), and fits
        the outputs ``q1_rad``, ``q1_dot_rad_s``, ``tip_deflection_m`` by default.
    """
    params = RigParams() if params is None else params
    imperfections = Imperfections() if imperfections is None else imperfections
    sensors = SensorNoise() if sensors is None else sensors
    runs = list(runs)
    if not runs:
        raise InvalidParameter("runs", "identify needs at least one recorded run")
    for i, run in enumerate(runs):
        if not isinstance(run, MotionResult):
            raise InvalidParameter("runs", f"runs[{i}] must be a MotionResult, "
                                   f"got {type(run).__name__}")
    names = list(dict.fromkeys(fit))
    if not names:
        raise InvalidParameter("fit", "fit must name at least one parameter")
    for name in names:
        if name in SENSOR_FIELDS:
            raise InvalidParameter("fit", f"{name} describes a sensor, not the plant; "
                                   "it cannot be fitted from the recorded channels")
        owner(name)
    chans = tuple(channels)
    for c in chans:
        if c not in CHANNELS:
            raise InvalidParameter("channels", f"unknown channel {c!r}; one of {CHANNELS}")
    if method == "output_error":
        return identify_output_error(
            runs, names, params, imperfections, sensors=sensors, window_s=window_s,
            channels=OE_CHANNELS if channels is MEASURED_CHANNELS else chans, progress=progress)
    if method != "closed_loop":
        raise InvalidParameter("method", f"method must be 'closed_loop' or 'output_error', "
                               f"got {method!r}")
    cols = [CHANNELS.index(c) for c in chans]
    measured = [np.asarray(r.data, dtype=np.float64)[:, cols] for r in runs]
    start = np.array([start_value(n, params, imperfections) for n in names])
    scale = np.array([abs(v) if v != 0 else ZERO_SCALES.get(n, 1.0)
                      for n, v in zip(names, start, strict=True)])
    lo, hi = np.array([bounds(n) for n in names]).T
    prob = _Problem(runs, names, params, imperfections, chans, start, scale, lo, hi, measured,
                    progress)
    first = prob.simulate(start)
    if first is None:
        raise InvalidParameter("runs", "the starting model diverges or the runs do not match "
                               "their experiments (a run stopped by the supervisor cannot be "
                               "re-simulated)")
    initial_rms = prob.channel_rms(start)

    # Which names can these runs determine? (Jacobian at the start, columns by relative step.)
    spread = np.sqrt(np.mean(np.concatenate(measured) ** 2, axis=0)
                     - np.mean(np.concatenate(measured), axis=0) ** 2)
    sigma = np.maximum(spread, 1e-12)
    base = np.concatenate([((s - m) / sigma).ravel() for s, m in zip(first, measured,
                                                                    strict=True)])
    jac0 = np.empty((base.size, len(names)))
    for i in range(len(names)):
        th = start.copy()
        th[i] = start[i] + 1e-3 * scale[i] if start[i] + 1e-3 * scale[i] <= hi[i] \
            else start[i] - 1e-3 * scale[i]
        sim = prob.simulate(th)
        pert = base if sim is None else np.concatenate(
            [((s - m) / sigma).ravel() for s, m in zip(sim, measured, strict=True)])
        jac0[:, i] = (pert - base) / (th[i] - start[i])
    not_ident = null_space_names(jac0, names)
    free = [i for i, n in enumerate(names) if n not in not_ident]

    theta = start.copy()
    result: Any = None
    loop_rms: FloatArray | None = None
    cov = np.zeros((0, 0))
    stages = 2
    for _ in range(4):  # fit; drop what the fit cannot determine; fit the rest again
        if not free:
            cov = np.zeros((0, 0))
            break
        for stage in range(stages):
            if stages == 2 and stage == 1:  # weight each channel by its own residual level
                sigma = np.maximum(prob.channel_rms(theta), 1e-9 * np.maximum(spread, 1e-12))
            theta, result = relative_stage(partial(prob.residuals, sigma=sigma), theta, free,
                                           scale, lo, hi, max_evaluations, diff_step=1e-4)
        stages = 1
        jac = result.jac / scale[free]  # d(residual)/dθ
        cov, _ = hac_covariance(jac, result.fun, blocks_of(measured), len(chans))
        enc_cov, loop_rms = prob.encoder_effects(theta, jac, sigma, free, encoder_replicates,
                                                 seed=0)
        cov = cov + enc_cov
        std = np.sqrt(np.clip(np.diag(cov), 0.0, None))
        dropped = null_space_names(jac, [names[i] for i in free])
        for k, i in enumerate(free):
            if names[i] not in dropped and std[k] > abs(theta[i]):
                dropped[names[i]] = (f"these runs barely determine it: its standard error "
                                     f"{std[k]:.3g} exceeds its estimate {theta[i]:.3g}")
        if not dropped:
            break
        not_ident.update(dropped)
        for i in free:
            if names[i] in dropped:
                theta[i] = start[i]  # it keeps its starting value
        free = [i for i in free if names[i] not in dropped]
    else:
        free = []  # still unresolved after four rounds: nothing is claimed
        cov = np.zeros((0, 0))
    final_rms = prob.channel_rms(theta)
    if loop_rms is None:  # nothing was fitted: the encoder's effect at the start
        _, loop_rms = prob.encoder_effects(theta, None, sigma, [], encoder_replicates, seed=0)
    residual_rms = dict(zip(chans, map(float, final_rms), strict=True))
    verdict = fit_verdict(
        residual_rms, sensor_noise(chans, sensors, [
            (r.experiment.imperfections.strain_gauge_noise_m, r.data.shape[0]) for r in runs]),
        dict(zip(chans, map(float, loop_rms), strict=True)))
    p_fit, i_fit = prob.models(theta)
    keep = list(range(len(free)))
    std = np.sqrt(np.clip(np.diag(cov), 0.0, None)) if cov.size else np.zeros(0)
    est = {names[free[k]]: float(theta[free[k]]) for k in keep}
    err = {names[free[k]]: float(std[k]) for k in keep}
    sub = cov[np.ix_(keep, keep)] if keep else np.zeros((0, 0))
    d = np.sqrt(np.clip(np.diag(sub), 1e-300, None))
    corr = (sub / np.outer(d, d)).tolist() if keep else []
    return Identification(
        fit=tuple(names), params=p_fit, imperfections=i_fit, estimates=est, stderr=err,
        initial={n: float(v) for n, v in zip(names, start, strict=True)},
        not_identifiable={n: not_ident[n] for n in names if n in not_ident},
        residual_rms=residual_rms,
        initial_residual_rms=dict(zip(chans, map(float, initial_rms), strict=True)),
        correlation=corr, n_runs=len(runs), n_samples=sum(m.shape[0] for m in measured),
        evaluations=prob.evaluations,
        success=bool(result.success) if result is not None else False,
        message=str(result.message) if result is not None else "nothing identifiable to fit",
        channels=chans, weights=dict(zip(chans, map(float, sigma), strict=True)),
        lack_of_fit=verdict.lack_of_fit, noise_sigma=verdict.noise_sigma,
        noise_ratio=verdict.noise_ratio,
        warnings=verdict.warnings + (() if result is None or result.success else (
            f"the optimiser stopped before converging: {result.message}",)))
