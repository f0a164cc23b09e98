"""Output-error identification on the open-loop plant, by multiple shooting (beyond the paper).

:func:`identify_output_error` fits the plant to what the rig recorded *without* re-simulating
its controller: each run's recorded motor torque drives the open-loop PRBM plant
(:mod:`vsl._oe_kernel`, the closed loop's own plant step) over short windows (default
:data:`DEFAULT_WINDOW_S`), and the plant's hub angle, hub velocity and tip deflection are
compared with the encoder, the velocity sensor and the strain gauges. Each window's initial
state (q1, q2, q̇1, q̇2) is estimated too (multiple shooting), so a window's error does not
carry into the next, and nothing the controller did with the sensors' noise (an ESO turning
the encoder's steps into torque) enters the fit: the torque it commanded is recorded.

The window states are separable: for given plant parameters θ each window's four states are a
small least-squares problem, solved by damped Gauss–Newton, and the outer fit over θ
(``scipy.optimize.least_squares``) uses the variable-projection residual and its Jacobian with
the window states' directions projected out (Kaufman's form). Standard errors come from that
Jacobian with the Newey–West covariance of :mod:`vsl._fitstats`; channels are weighted by their
residual level, and the lack-of-fit verdict (:mod:`vsl.identification`) compares each with the
sensors' stated noise combined with what the torque sensor's noise does to the outputs (the
torque is the fit's input: its noise, re-drawn, is propagated through the re-fitted windows).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from functools import partial

import numpy as np
from numpy.typing import NDArray

from vsl import _sim_kernel as sk
from vsl._fitparams import ZERO_SCALES, bounds, relative_stage, start_value, with_values
from vsl._fitstats import blocks_of, hac_covariance, null_space_names
from vsl._oe_kernel import open_loop_windows
from vsl._shooting import window_inverse as _window_inverse
from vsl._shooting import window_products as _window_products
from vsl._validate import InvalidParameter
from vsl.experiment import plant_config, prepare_motion
from vsl.identification import Identification, fit_verdict, sensor_noise
from vsl.params import RigParams
from vsl.sensors import SensorNoise
from vsl.sim import CHANNELS, Imperfections, MotionResult

FloatArray = NDArray[np.float64]

OE_CHANNELS: tuple[str, ...] = ("q1_rad", "q1_dot_rad_s", "tip_deflection_m")
"""The plant outputs the output-error fit compares (the recorded torque is its input)."""
DEFAULT_WINDOW_S = 0.1
"""Length of a shooting window [s]: long enough for the friction and the link's damping to
act, short enough that the torque sensor's noise, integrated, stays below the encoder's."""
_STATE_SCALE = np.array([1e-5, 1e-6, 1e-4, 1e-4])
"""Typical uncertainty of a window's initial q1, q2 [rad], q̇1, q̇2 [rad/s] (steps, tolerances)."""


@dataclass
class _Run:
    tau: FloatArray
    """Recorded motor torque [N·m], one value per cycle."""
    meas: FloatArray
    """Recorded channels (n × channels)."""
    starts: NDArray[np.int64]
    """First cycle of each window."""
    lengths: NDArray[np.int64]
    p_cmd: FloatArray
    p0: float
    x0: FloatArray
    """Current estimate of each window's initial state (windows × 4)."""
    run: MotionResult
    guess: FloatArray = field(default_factory=lambda: np.zeros((0, 4)))
    """Each window's initial state read from the recorded signals (a fresh start)."""
    jx: FloatArray | None = None
    """The states' Jacobian last computed (kept while it serves)."""


def _prepare(run: MotionResult, index: int, params: RigParams, chans: tuple[str, ...],
             window: int) -> _Run:
    try:
        setup = prepare_motion(run.experiment, params)
    except InvalidParameter as exc:
        raise InvalidParameter("runs", f"runs[{index}]'s experiment cannot be planned "
                               f"on the starting model: {exc}") from exc
    data = np.asarray(run.data, dtype=np.float64)
    n = data.shape[0]
    if setup.pressure_command_pa.shape[0] != n:
        raise InvalidParameter("runs", f"runs[{index}] has {n} samples but its experiment "
                               f"plans {setup.pressure_command_pa.shape[0]} (a run stopped by "
                               "the supervisor cannot be fitted)")
    starts = np.arange(0, n, window, dtype=np.int64)
    if starts.size > 1 and n - starts[-1] < window // 2:
        starts = starts[:-1]  # a short tail joins the window before it
    lengths = np.diff(np.append(starts, n))
    gl = setup.plant_config.coeffs.gamma_l
    q2 = np.arctan(data[:, CHANNELS.index("tip_deflection_m")] / gl)  # eq. (17)
    lead = np.minimum(starts + 4, n - 1)
    x0 = np.column_stack([data[starts, CHANNELS.index("q1_rad")], q2[starts],
                          data[starts, CHANNELS.index("q1_dot_rad_s")],
                          (q2[lead] - q2[starts]) * run.experiment.control_rate_hz
                          / np.maximum(lead - starts, 1)])
    return _Run(np.ascontiguousarray(data[:, CHANNELS.index("torque_nm")]),
                data[:, [CHANNELS.index(c) for c in chans]], starts, lengths,
                np.ascontiguousarray(setup.pressure_command_pa), setup.initial_pressure_pa,
                x0, run, x0.copy())


class _Problem:
    """The runs, their windows and the plant for parameters θ."""

    def __init__(self, runs: list[_Run], names: list[str], params: RigParams,
                 imperfections: Imperfections, chans: tuple[str, ...],
                 progress: Callable[[int, float], None] | None) -> None:
        self.runs, self.names, self.params, self.imp = runs, names, params, imperfections
        self.chans, self.progress = chans, progress
        self.evaluations = 0
        self.last: tuple[FloatArray, list[FloatArray], list[FloatArray]] | None = None
        """θ, the weighted residuals and the states' Jacobians of the last evaluation ..."""
        self.last_sigma = np.zeros(0)
        """... and the channel weights it used."""

    def configs(self, theta: FloatArray) -> list[sk.PlantConfig] | None:
        try:
            p, imp = with_values(self.names, theta, self.params, self.imp)
            return [plant_config(replace(r.run.experiment, imperfections=imp), p)
                    for r in self.runs]
        except InvalidParameter:
            return None

    def outputs(self, cfg: sk.PlantConfig, run: _Run, x0: FloatArray,
                tau: FloatArray | None = None) -> FloatArray:
        """The plant's channels over every window of ``run`` from the states ``x0``."""
        states = np.empty((run.tau.shape[0], 4))
        open_loop_windows(cfg, run.tau if tau is None else tau, run.p_cmd, run.p0, run.starts,
                          np.ascontiguousarray(x0), states)
        cols = {"q1_rad": states[:, 0], "q2_rad": states[:, 1], "q1_dot_rad_s": states[:, 2],
                "tip_deflection_m": cfg.coeffs.gamma_l * np.tan(states[:, 1])}
        return np.column_stack([cols[c] for c in self.chans])

    def state_jacobian(self, cfg: sk.PlantConfig, run: _Run, x: FloatArray, r: FloatArray,
                       sigma: FloatArray, tau: FloatArray | None) -> FloatArray:
        """d(weighted residual)/d(window state) at the states ``x`` (n × channels × 4)."""
        steps = 0.1 * _STATE_SCALE
        jx = np.empty((*r.shape, 4))
        for j in range(4):
            xp = x.copy()
            xp[:, j] += steps[j]
            jx[:, :, j] = ((self.outputs(cfg, run, xp, tau) - run.meas) / sigma - r) / steps[j]
        return jx

    def descend(self, cfg: sk.PlantConfig, run: _Run, x: FloatArray, sigma: FloatArray,
                tau: FloatArray | None, jx: FloatArray | None,
                iterations: int = 25,
                max_fresh: int = 3) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """Gauss–Newton per window from the states ``x``, the states' Jacobian ``jx`` kept
        while it lowers every window's misfit (a chord method) and re-computed when not.
        Returns the states, the weighted residuals, each window's cost and the Jacobian."""
        x = x.copy()
        r = (self.outputs(cfg, run, x, tau) - run.meas) / sigma
        cost = np.add.reduceat(np.sum(r * r, axis=1), run.starts)
        if jx is None or jx.shape[:2] != r.shape:
            jx = self.state_jacobian(cfg, run, x, r, sigma, tau)
        ginv = _window_inverse(jx, run)
        alpha = np.ones(len(run.starts))  # step length per window (cut on a failure)
        fresh = 0  # Jacobians computed afresh (each costs four simulations)
        for _ in range(iterations):
            b = _window_products(jx, r[..., None], run)[..., 0]
            dx = -np.matmul(ginv, b[..., None])[..., 0]
            gain = -np.sum(b * dx, axis=1)  # what Gauss–Newton expects to gain per window
            total = float(np.sum(cost))
            # windows not at their minimum and not stalled (steps cut four times running,
            # e.g. where friction holds the hub: the restart of solve_states takes them)
            live = (gain > 1e-9 * total / len(cost)) & (alpha > 0.01)
            if float(np.sum(gain[live])) < 1e-9 * total + 1e-12:
                break  # what Gauss–Newton could still gain is negligible
            dx *= (alpha * live)[:, None]
            rn = (self.outputs(cfg, run, x + dx, tau) - run.meas) / sigma
            cn = np.add.reduceat(np.sum(rn * rn, axis=1), run.starts)
            ok = live & (cn <= cost)
            rows = np.repeat(ok, run.lengths)
            x[ok] += dx[ok]
            r[rows], cost[ok] = rn[rows], cn[ok]
            alpha = np.where(ok | ~live, np.minimum(2.0 * alpha, 1.0), 0.25 * alpha)
            failed = float(np.sum(gain[live & ~ok]))
            if failed > 0.1 * float(np.sum(gain[live])) and fresh < max_fresh:
                fresh += 1
                # the kept Jacobian no longer serves where most is to gain: a fresh one
                jx = self.state_jacobian(cfg, run, x, r, sigma, tau)
                ginv = _window_inverse(jx, run)
        return x, r, cost, jx

    def solve_states(self, cfgs: list[sk.PlantConfig], sigma: FloatArray,
                     taus: list[FloatArray] | None = None) -> tuple[list[FloatArray],
                                                                    list[FloatArray]]:
        """Each window's best initial state for the plants ``cfgs``, from the runs' current
        estimates (which it updates). A window left far above the typical misfit (a local
        minimum, e.g. where friction holds the hub) is started again from the recorded
        signals, and keeps the better of the two. Returns per run the weighted residuals
        (n × channels) and the states' Jacobian (n × channels × 4)."""
        out_r, out_j = [], []
        for i, (run, cfg) in enumerate(zip(self.runs, cfgs, strict=True)):
            tau = None if taus is None else taus[i]
            x, r, cost, jx = self.descend(cfg, run, run.x0, sigma, tau, run.jx)
            per = cost / run.lengths
            bad = per > 3.0 * np.median(per)
            if np.any(bad):
                x2, r2, c2, _ = self.descend(cfg, run, np.where(bad[:, None], run.guess, x),
                                             sigma, tau, None)
                better = c2 < cost
                x[better] = x2[better]
                rows = np.repeat(better, run.lengths)
                r[rows] = r2[rows]
                if np.any(better):
                    jx = self.state_jacobian(cfg, run, x, r, sigma, tau)
            if taus is None:
                run.x0, run.jx = x, jx
            out_r.append(r)
            out_j.append(jx)
        return out_r, out_j

    def residuals(self, theta: FloatArray, sigma: FloatArray) -> FloatArray:
        """The variable-projection residual: every window at its best initial state."""
        self.evaluations += 1
        cfgs = self.configs(theta)
        if cfgs is None:
            self.last = None
            return np.concatenate([np.full(r.meas.size, 1e3) for r in self.runs])  # a wall
        rs, jxs = self.solve_states(cfgs, sigma)
        self.last, self.last_sigma = (theta.copy(), rs, jxs), sigma.copy()
        res = np.concatenate([r.ravel() for r in rs])
        if not np.all(np.isfinite(res)):
            self.last = None
            return np.concatenate([np.full(r.meas.size, 1e3) for r in self.runs])
        if self.progress is not None:
            self.progress(self.evaluations, 0.5 * float(res @ res))
        return res

    def jacobian(self, theta: FloatArray, free: list[int], step: FloatArray,
                 sigma: FloatArray) -> FloatArray:
        """d(residual)/d(θ[free] / step) at the windows' current states, with the states'
        directions projected out of each window."""
        if self.last is None or not np.array_equal(self.last[0], theta):
            self.residuals(theta, sigma)
        if self.last is None:
            return np.zeros((sum(r.meas.size for r in self.runs), len(free)))
        _, rs, jxs = self.last
        cols = []
        for i in free:
            h = 1e-4
            th = theta.copy()
            th[i] += step[i] * h
            cfgs = self.configs(th)
            if cfgs is None:  # at a bound: step the other way
                h, th[i] = -h, theta[i] - step[i] * h
                cfgs = self.configs(th)
            assert cfgs is not None
            cols.append([((self.outputs(c, run, run.x0) - run.meas) / sigma - r) / h
                         for c, run, r in zip(cfgs, self.runs, rs, strict=True)])
        parts = []
        for k, (run, jx) in enumerate(zip(self.runs, jxs, strict=True)):
            jt = np.stack([c[k] for c in cols], axis=-1)  # n × channels × free
            b = _window_products(jx, jt, run)
            coef = np.matmul(_window_inverse(jx, run), b)  # windows × 4 × free
            jt = jt - np.matmul(jx, np.repeat(coef, run.lengths, axis=0))
            parts.append(jt.reshape(-1, len(free)))
        return np.concatenate(parts)

    def channel_rms(self, theta: FloatArray, sigma: FloatArray) -> FloatArray:
        if self.last is None or not np.array_equal(self.last[0], theta) \
                or not np.array_equal(self.last_sigma, sigma):
            self.residuals(theta, sigma)
        if self.last is None:
            return np.full(len(self.chans), np.inf)
        rs = self.last[1]
        sq = sum(np.sum((r * sigma) ** 2, axis=0) for r in rs)
        return np.asarray(np.sqrt(sq / sum(r.shape[0] for r in rs)))

    def torque_effect(self, theta: FloatArray, sigma: FloatArray, torque_noise_nm: float,
                      replicates: int, seed: int) -> FloatArray:
        """RMS change of each fitted channel when the recorded torque's noise is drawn again
        (the windows re-fitted each time) [channel units]: what the input's noise leaves."""
        cfgs = self.configs(theta)
        if cfgs is None or torque_noise_nm <= 0 or replicates <= 0:
            return np.zeros(len(self.chans))
        keep = [r.x0.copy() for r in self.runs]
        clean, _ = self.solve_states(cfgs, sigma)
        rng = np.random.default_rng(seed)
        sq, n = np.zeros(len(self.chans)), 0
        for _ in range(replicates):
            taus = [r.tau + rng.normal(0.0, torque_noise_nm, r.tau.shape) for r in self.runs]
            noisy, _ = self.solve_states(cfgs, sigma, taus)
            sq += sum(np.sum(((a - b) * sigma) ** 2, axis=0)
                      for a, b in zip(noisy, clean, strict=True))
            n += sum(a.shape[0] for a in noisy)
            for r, x in zip(self.runs, keep, strict=True):
                r.x0 = x.copy()
        return np.asarray(np.sqrt(sq / n))


def identify_output_error(
    runs: Sequence[MotionResult], names: list[str], params: RigParams,
    imperfections: Imperfections, *, channels: tuple[str, ...], sensors: SensorNoise,
    max_evaluations: int = 60, window_s: float = DEFAULT_WINDOW_S,
    torque_replicates: int = 4,
    progress: Callable[[int, float], None] | None = None,
) -> Identification:
    """Fit ``names`` to ``runs`` by output error on the open-loop plant (the module doc).

    Called by :func:`vsl.identify.identify` with ``method="output_error"``, which checks the
    arguments; ``channels`` must be outputs of the plant (:data:`OE_CHANNELS`, or ``q2_rad``).
    """
    for c in channels:
        if c not in (*OE_CHANNELS, "q2_rad"):
            raise InvalidParameter("channels", f"{c} is not an output of the open-loop plant; "
                                   f"the output-error fit compares a subset of {OE_CHANNELS}"
                                   + (" (the recorded torque is its input)"
                                      if c == "torque_nm" else ""))
    rate = runs[0].experiment.control_rate_hz
    window = round(window_s * rate)
    if not window >= 8:
        raise InvalidParameter("window_s", f"window_s must cover at least 8 control cycles "
                               f"({8 / rate:g} s), got {window_s!r}")
    prepared = [_prepare(r, i, params, channels, window) for i, r in enumerate(runs)]
    prob = _Problem(prepared, names, params, imperfections, channels, progress)
    start = np.array([start_value(n, params, imperfections) for n in names])
    scale = np.array([abs(v) if v != 0 else ZERO_SCALES.get(n, 1.0)
                      for n, v in zip(names, start, strict=True)])
    lo, hi = np.array([bounds(n) for n in names]).T
    stated = sensor_noise(channels, sensors, [
        (r.experiment.imperfections.strain_gauge_noise_m, r.data.shape[0]) for r in runs])
    meas = np.concatenate([r.meas for r in prepared])
    spread = np.maximum(np.std(meas, axis=0), 1e-12)
    sigma = np.array([stated[c] if stated[c] > 0 else spread[k]
                      for k, c in enumerate(channels)])
    initial_rms = prob.channel_rms(start, sigma)
    if not np.all(np.isfinite(initial_rms)):
        raise InvalidParameter("runs", "the starting model diverges on the recorded torque")
    jac0 = prob.jacobian(start, list(range(len(names))), scale, sigma)
    not_ident = null_space_names(jac0, names)
    free = [i for i, n in enumerate(names) if n not in not_ident]
    theta, result, cov = start.copy(), None, np.zeros((0, 0))
    for rounds in range(4):  # fit; drop what the runs barely determine; fit the rest again
        if not free:
            break
        for _ in range(2 if rounds == 0 else 1):  # second stage: weights by residual level
            theta, result = relative_stage(
                partial(prob.residuals, sigma=sigma), theta, free, scale, lo, hi,
                max_evaluations,
                jacobian=partial(prob.jacobian, free=free, step=scale, sigma=sigma),
                tol=1e-8)
            sigma = np.maximum(prob.channel_rms(theta, sigma), 1e-9 * spread)
        prob.residuals(theta, sigma)
        jac = prob.jacobian(theta, free, scale, sigma) / scale[free]
        assert prob.last is not None
        res = np.concatenate([r.ravel() for r in prob.last[1]])
        cov, _ = hac_covariance(jac, res, blocks_of([r.meas for r in prepared]), len(channels))
        std = np.sqrt(np.clip(np.diag(cov), 0.0, None))
        dropped = null_space_names(jac, [names[i] for i in free])
        for k, i in enumerate(free):
            if names[i] not in dropped and std[k] > abs(theta[i]):
                dropped[names[i]] = (f"these runs barely determine it: its standard error "
                                     f"{std[k]:.3g} exceeds its estimate {theta[i]:.3g}")
        if not dropped:
            break
        not_ident.update(dropped)
        theta[[i for i in free if names[i] in dropped]] = start[
            [i for i in free if names[i] in dropped]]
        free = [i for i in free if names[i] not in dropped]
        cov = np.zeros((0, 0))
    final_rms = prob.channel_rms(theta, sigma)
    loop = prob.torque_effect(theta, sigma, sensors.torque_noise_nm, torque_replicates, seed=0)
    residual_rms = dict(zip(channels, map(float, final_rms), strict=True))
    verdict = fit_verdict(residual_rms, stated, dict(zip(channels, map(float, loop),
                                                         strict=True)))
    p_fit, i_fit = with_values(names, theta, params, imperfections)
    std = np.sqrt(np.clip(np.diag(cov), 0.0, None)) if cov.size else np.zeros(0)
    d = np.sqrt(np.clip(np.diag(cov), 1e-300, None)) if cov.size else np.zeros(0)
    return Identification(
        fit=tuple(names), params=p_fit, imperfections=i_fit,
        estimates={names[i]: float(theta[i]) for i in free},
        stderr={names[i]: float(std[k]) for k, i in enumerate(free)},
        initial={n: float(v) for n, v in zip(names, start, strict=True)},
        not_identifiable={n: not_ident[n] for n in names if n in not_ident},
        residual_rms=residual_rms,
        initial_residual_rms=dict(zip(channels, map(float, initial_rms), strict=True)),
        correlation=(cov / np.outer(d, d)).tolist() if cov.size else [],
        n_runs=len(runs), n_samples=int(meas.shape[0]), evaluations=prob.evaluations,
        success=bool(result.success) if result is not None else False,
        message=str(result.message) if result is not None else "nothing identifiable to fit",
        channels=channels, weights=dict(zip(channels, map(float, sigma), strict=True)),
        lack_of_fit=verdict.lack_of_fit, noise_sigma=verdict.noise_sigma,
        noise_ratio=verdict.noise_ratio, method="output_error",
        warnings=verdict.warnings + (() if result is None or result.success else (
            f"the optimiser stopped before converging: {result.message}",)))
