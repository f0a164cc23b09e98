"""Identify the contact law of a covering from recorded impact runs (beyond the paper).

The paper gives no contact parameters; :data:`vsl.contact.CONTACTS` holds a calibration to its
prose. :func:`identify_contact` fits the Hunt–Crossley law F = k δ^n (1 + λ δ̇), λ = α(e)/v
(:class:`vsl.contact.ContactLaw`: stiffness k, exponent n, restitution e) to what a rig records
of its impacts: the contact force, the head's acceleration, the hub angle and the tip
deflection.

Output error on the open-loop impact: each run's recorded motor torque drives the arm, the
contact and the head on its neck (:mod:`vsl._contact_kernel`, the impact loop's own plant step)
from shortly before the first contact (:data:`PRE_CONTACT_S`) to the end of the last contact
phase, and the model's channels are compared with the recorded ones, each weighted by its
sensor's noise (:class:`vsl.impact_sensors.ImpactSensorNoise`). The arm's state at the window's
start (q1, q2, q̇1, q̇2) is fitted with the law (one set per run): it carries the impact speed
and the contact angle, which neither the plan nor the approach fixes to the precision a
sub-millimetre contact needs, and nothing the controller did enters the fit. The fit runs in
log k, n and e with ``scipy.optimize.least_squares``; a first stage fits the states alone at
the starting law (the "before" residuals, and a warm start).

Standard errors come from the Jacobian at the solution with the Newey–West covariance of
:mod:`vsl._fitstats` (the run states' directions included, so their uncertainty is carried),
and the result carries the lack-of-fit verdict of :mod:`vsl.identification`: per channel,
RMS(measured − model) / σ > 2 ⇒ lack of fit, σ the stated noise. A law of the wrong form (an
exponent held at a wrong value, a head the model does not describe) cannot reach the noise, and
the verdict says so. :mod:`vsl.contact_holdout` checks the law on impacts the fit did not see.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from vsl import _impact_kernel as ik
from vsl._contact_kernel import open_loop_impact
from vsl._fitstats import hac_covariance
from vsl._validate import InvalidParameter
from vsl.contact import CONTACTS, ContactLaw, hunt_crossley_alpha
from vsl.experiment import prepare_motion
from vsl.identification import LACK_OF_FIT_RATIO, fit_verdict
from vsl.impact import IMPACT_CHANNELS, ImpactResult, head_config
from vsl.impact_sensors import ImpactSensorNoise
from vsl.params import RigParams

FloatArray = NDArray[np.float64]

CONTACT_FIT: tuple[str, ...] = ("stiffness", "exponent", "restitution")
"""The parameters of a :class:`ContactLaw` the fit may identify (all, by default)."""
CONTACT_CHANNELS: tuple[str, ...] = ("contact_force_n", "head_accel_m_s2", "q1_rad",
                                     "tip_deflection_m")
"""The recorded channels the fit compares (the recorded torque is its input)."""
PRE_CONTACT_S = 0.002
"""The window starts this long before the first recorded contact [s] (4 control cycles)."""
POST_CONTACT_S = 0.005
"""... and ends this long after the last contact phase of the record [s]."""
_STATE_SCALE = np.array([1e-5, 1e-5, 1e-3, 1e-2])
"""Step scale of a window's initial q1, q2 [rad], q̇1, q̇2 [rad/s] (a few encoder steps)."""
_BOUNDS = {"stiffness": (-math.inf, math.inf), "exponent": (1.0, 3.0),
           "restitution": (0.02, 1.0)}
"""Bounds of the optimiser's variables (log k, n, e)."""
_SOURCES = {"contact_force_n": "the force sensor's noise (force_noise_n)",
            "head_accel_m_s2": "the accelerometer's noise (head_accel_noise_m_s2)",
            "q1_rad": "the encoder's quantisation step/√12",
            "tip_deflection_m": "the strain gauges' noise (strain_gauge_noise_m)"}
_ADVICE = ("the contact law's form (its exponent, if held), the head (mass, neck) or the arm's "
           "model differ from the rig's: fit the exponent too, check the covering, or "
           "calibrate the arm first")


@dataclass(frozen=True)
class ContactIdentification:
    """The result of :func:`identify_contact`."""

    covering: str
    law: ContactLaw
    """The starting law with the identified values in place."""
    fit: tuple[str, ...]
    estimates: dict[str, float]
    """Identified value of each fitted name (k [N/m^n], n [-], e [-])."""
    stderr: dict[str, float]
    """Standard error of each fitted name (same units)."""
    initial: dict[str, float]
    correlation: list[list[float]]
    """Correlation matrix of the estimates (order of ``fit``)."""
    covariance: list[list[float]]
    """Covariance of (log k, n, e) restricted to the fitted names (order of ``fit``; log k
    where k is fitted) — what :mod:`vsl.contact_holdout` propagates."""
    residual_rms: dict[str, float]
    """RMS of measured − model per channel after the fit [channel units]."""
    initial_residual_rms: dict[str, float]
    """The same with the starting law (the run states fitted to it)."""
    noise_sigma: dict[str, float]
    noise_ratio: dict[str, float | None]
    lack_of_fit: bool
    warnings: tuple[str, ...]
    impact_speed_m_s: tuple[float, ...]
    """Each run's fitted closing speed of the tip on the head at the window's start [m/s]."""
    n_runs: int
    n_samples: int
    evaluations: int
    success: bool
    message: str

    def summary(self) -> str:
        """A plain-text table of estimates, standard errors and residuals."""
        lines = [f"contact law of the {self.covering!r} covering from {self.n_runs} impact(s)",
                 f"{'parameter':12s} {'start':>12s} {'estimate':>12s} {'stderr':>10s}"]
        for name in self.fit:
            lines.append(f"{name:12s} {self.initial[name]:12.5g} {self.estimates[name]:12.5g} "
                         f"{self.stderr[name]:10.2g}")
        lines.append("channel residual RMS (start law → fitted):")
        for c, rms in self.residual_rms.items():
            ratio = self.noise_ratio.get(c)
            lines.append(f"  {c:18s} {self.initial_residual_rms[c]:.4g} → {rms:.4g}"
                         + (f"  ({ratio:.3g}× noise)" if ratio is not None else ""))
        lines.append(f"lack of fit: {'YES' if self.lack_of_fit else 'no'} (RMS/σ > "
                     f"{LACK_OF_FIT_RATIO:g} on a channel)")
        lines.extend(f"warning: {w}" for w in self.warnings)
        return "\n".join(lines)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready description."""
        return {"covering": self.covering,
                "law": {"stiffness": self.law.stiffness, "exponent": self.law.exponent,
                        "restitution": self.law.restitution},
                "fit": list(self.fit), "estimates": self.estimates, "stderr": self.stderr,
                "initial": self.initial, "correlation": self.correlation,
                "covariance": self.covariance, "residual_rms": self.residual_rms,
                "initial_residual_rms": self.initial_residual_rms,
                "noise_sigma": self.noise_sigma, "noise_ratio": self.noise_ratio,
                "lack_of_fit": self.lack_of_fit, "warnings": list(self.warnings),
                "impact_speed_m_s": list(self.impact_speed_m_s), "n_runs": self.n_runs,
                "n_samples": self.n_samples, "evaluations": self.evaluations,
                "success": self.success, "message": self.message}


@dataclass
class _Impact:
    """One run prepared for the fit: its plant, head, recorded torque and window."""

    plant: Any
    head: ik.HeadConfig
    k_link: float
    tau: FloatArray
    """Recorded motor torque, one value per control cycle of the window [N·m]."""
    meas: FloatArray
    """Recorded channels over the window (rows × channels)."""
    guess: FloatArray
    """The arm's state (q1, q2, q̇1, q̇2) at the window's start, read from the recording."""
    n_sub: int
    speed_m_s: float
    """The planned impact speed, which λ = α(e)/v refers to [m/s]."""

    def simulate(self, law: FloatArray, state: FloatArray) -> FloatArray:
        """The model's :data:`CONTACT_CHANNELS` for law (log k, n, e) and the arm's initial
        ``state``."""
        hc = self.head._replace(stiffness=math.exp(law[0]), exponent=law[1],
                                damping_factor_s_per_m=_alpha(law[2]) / self.speed_m_s)
        out = np.empty((self.meas.shape[0], 4))
        y0 = np.array([*state, 0.0, 0.0])  # the head rests before the first contact
        open_loop_impact(self.plant, hc, self.k_link, self.tau, y0, self.n_sub, out)
        return out


def _alpha(e: float) -> float:
    return hunt_crossley_alpha(min(max(float(e), 1e-6), 1.0))


def _slope(y: FloatArray, fs: float) -> float:
    t = np.arange(y.size) / fs
    return float(np.polyfit(t, y, 1)[0]) if y.size >= 2 else 0.0


def _prepare(run: ImpactResult, index: int, params: RigParams, sensors: ImpactSensorNoise,
             cols: list[int]) -> _Impact:
    exp = run.experiment
    motion = exp.motion_experiment(params)
    setup = prepare_motion(motion, params)
    theta_h = float(setup.trajectory.sample(np.array(0.5 * setup.trajectory.duration_s))[0])
    data = np.asarray(run.data, dtype=np.float64)
    ch = IMPACT_CHANNELS.index
    force = data[:, ch("contact_force_n")]
    detect = max(10.0 * sensors.force_noise_n, 0.05)
    on = np.flatnonzero(force > detect)
    if on.size == 0:
        raise InvalidParameter("runs", f"runs[{index}] records no contact force above "
                               f"{detect:g} N: it cannot inform the contact law")
    fs = run.sample_rate_hz
    per_cycle = round(fs / motion.control_rate_hz)
    row0 = max(0, (int(on[0]) - round(PRE_CONTACT_S * fs)) // per_cycle * per_cycle)
    end = min(data.shape[0], int(on[-1]) + round(POST_CONTACT_S * fs))
    cycles = max(1, (end - row0) // per_cycle)
    rows = slice(row0, row0 + cycles * per_cycle)
    gl = setup.plant_config.coeffs.gamma_l
    q1 = data[rows, ch("q1_rad")]
    q2 = np.arctan(data[rows, ch("tip_deflection_m")] / gl)  # eq. (17)
    lead = max(2, int(on[0]) - row0)  # the rows before the contact
    guess = np.array([q1[0], q2[0], _slope(q1[:lead], fs), _slope(q2[:lead], fs)])
    k_link = run.metrics.k_link_n_per_m
    if not math.isfinite(k_link):
        raise InvalidParameter("runs", f"runs[{index}] does not say the link's stiffness at "
                               "the contact (metrics.k_link_n_per_m)")
    return _Impact(
        plant=setup.plant_config, head=head_config(exp, params, theta_h), k_link=k_link,
        tau=np.ascontiguousarray(data[rows, ch("torque_nm")].reshape(cycles, per_cycle)
                                 .mean(axis=1)),
        meas=data[rows][:, cols], guess=guess,
        n_sub=round(exp.plant_rate_hz / motion.control_rate_hz),
        speed_m_s=exp.impact_speed_m_s)


class _Problem:
    """The runs and the fit's vector z = (law variables, 4 states per run)."""

    def __init__(self, impacts: list[_Impact], start: FloatArray, free: list[int],
                 sigma: FloatArray, cols: list[int]) -> None:
        self.impacts, self.start, self.free, self.sigma, self.cols = (impacts, start, free,
                                                                      sigma, cols)
        self.evaluations = 0

    def split(self, z: FloatArray, with_law: bool) -> tuple[FloatArray, list[FloatArray]]:
        law = self.start.copy()
        k = len(self.free) if with_law else 0
        if with_law:
            law[self.free] = z[:k]
        states = [imp.guess + z[k + 4 * i:k + 4 * i + 4] * _STATE_SCALE
                  for i, imp in enumerate(self.impacts)]
        return law, states

    def run_residual(self, i: int, law: FloatArray, state: FloatArray) -> FloatArray:
        imp = self.impacts[i]
        return np.asarray(((imp.simulate(law, state) - imp.meas)
                           / self.sigma).ravel())

    def residuals(self, z: FloatArray, with_law: bool = True) -> FloatArray:
        self.evaluations += 1
        law, states = self.split(z, with_law)
        r = np.concatenate([self.run_residual(i, law, s) for i, s in enumerate(states)])
        return r if np.all(np.isfinite(r)) else np.full(r.shape, 1e6)

    def jacobian(self, z: FloatArray, with_law: bool = True) -> FloatArray:
        law, states = self.split(z, with_law)
        k = len(self.free) if with_law else 0
        sizes = [imp.meas.size for imp in self.impacts]
        jac = np.zeros((sum(sizes), k + 4 * len(self.impacts)))
        row = 0
        for i, state in enumerate(states):
            base = self.run_residual(i, law, state)
            for j in range(k):
                h = 1e-6
                lp = law.copy()
                lp[self.free[j]] += h
                if lp[self.free[j]] > _BOUNDS[CONTACT_FIT[self.free[j]]][1]:
                    h, lp[self.free[j]] = -h, law[self.free[j]] - 1e-6
                jac[row:row + base.size, j] = (self.run_residual(i, lp, state) - base) / h
            for j in range(4):
                sp = state.copy()
                sp[j] += 1e-3 * _STATE_SCALE[j]
                jac[row:row + base.size, k + 4 * i + j] = (
                    self.run_residual(i, law, sp) - base) / 1e-3
            row += base.size
        self.evaluations += 1
        return jac

    def channel_rms(self, law: FloatArray, states: list[FloatArray]) -> FloatArray:
        sq = np.zeros(len(self.cols))
        n = 0
        for i, s in enumerate(states):
            imp = self.impacts[i]
            sq += np.sum((imp.simulate(law, s) - imp.meas) ** 2, axis=0)
            n += imp.meas.shape[0]
        return np.asarray(np.sqrt(sq / n))


def _law_vector(law: ContactLaw) -> FloatArray:
    return np.array([math.log(law.stiffness), law.exponent, law.restitution])


def _check(runs: Sequence[ImpactResult], covering: str, fit: Sequence[str]) -> list[str]:
    if covering not in CONTACTS:
        raise InvalidParameter("covering", f"covering must be one of {sorted(CONTACTS)}, "
                               f"got {covering!r}")
    if not runs:
        raise InvalidParameter("runs", "identify_contact needs at least one impact run")
    for i, run in enumerate(runs):
        if not isinstance(run, ImpactResult):
            raise InvalidParameter("runs", f"runs[{i}] must be an ImpactResult, "
                                   f"got {type(run).__name__}")
        if run.experiment.covering != covering:
            raise InvalidParameter("runs", f"runs[{i}] struck with the "
                                   f"{run.experiment.covering!r} covering, not {covering!r}: "
                                   "fit each covering's runs on their own")
    names = list(dict.fromkeys(fit))
    bad = [n for n in names if n not in CONTACT_FIT]
    if bad or not names:
        raise InvalidParameter("fit", f"fit must name some of {CONTACT_FIT}, got {list(fit)}")
    return names


def identify_contact(
    runs: Sequence[ImpactResult], covering: str = "rigid", *,
    fit: Sequence[str] = CONTACT_FIT, start: ContactLaw | None = None,
    params: RigParams | None = None, sensors: ImpactSensorNoise | None = None,
    max_evaluations: int = 60,
) -> ContactIdentification:
    """Fit the contact law of ``covering`` to recorded impact runs (the module doc).

    Parameters
    ----------
    runs : sequence of ImpactResult
        Recorded impacts with that covering (their experiments as they were run).
    covering : {"rigid", "foam"}
    fit : names of :data:`CONTACT_FIT`
        The law's parameters to identify; the others keep ``start``'s values.
    start : ContactLaw, optional
        The starting law (default: ``CONTACTS[covering]``).
    params : RigParams, optional
        The arm (default: the nominal rig; pass a motion calibration's).
    sensors : ImpactSensorNoise, optional
        The recording sensors' noise: the channels' weights and the verdict's σ.
    max_evaluations : int
        Bound on Jacobian evaluations of each least-squares stage.
    """
    from scipy.optimize import least_squares  # here: 0.2 s to import, for every process

    names = _check(runs, covering, fit)
    params = RigParams() if params is None else params
    sensors = ImpactSensorNoise() if sensors is None else sensors
    law0 = CONTACTS[covering] if start is None else start
    cols = [IMPACT_CHANNELS.index(c) for c in CONTACT_CHANNELS]
    impacts = [_prepare(r, i, params, sensors, cols) for i, r in enumerate(runs)]
    stated = np.array([sensors.sigma(c) for c in CONTACT_CHANNELS])
    spread = np.std(np.concatenate([imp.meas for imp in impacts]), axis=0)
    sigma = np.where(stated > 0, stated, np.maximum(1e-3 * spread, 1e-12))
    free = [CONTACT_FIT.index(n) for n in CONTACT_FIT if n in names]
    prob = _Problem(impacts, _law_vector(law0), free, sigma, cols)

    n_states = 4 * len(impacts)
    first = least_squares(lambda z: prob.residuals(z, False), np.zeros(n_states),
                          jac=lambda z: prob.jacobian(z, False), method="trf",
                          max_nfev=max_evaluations, xtol=1e-10, ftol=1e-10)
    _, states0 = prob.split(first.x, False)
    initial_rms = prob.channel_rms(prob.start, states0)
    z0 = np.concatenate([prob.start[free], first.x])
    lo = np.concatenate([[_BOUNDS[CONTACT_FIT[j]][0] for j in free], np.full(n_states, -np.inf)])
    hi = np.concatenate([[_BOUNDS[CONTACT_FIT[j]][1] for j in free], np.full(n_states, np.inf)])
    z0 = np.clip(z0, lo, hi)
    result = least_squares(prob.residuals, z0, jac=prob.jacobian, bounds=(lo, hi),
                           method="trf", x_scale="jac", max_nfev=max_evaluations,
                           xtol=1e-12, ftol=1e-12, gtol=1e-10)
    law_vec, states = prob.split(result.x, True)
    jac = prob.jacobian(result.x)
    res = prob.residuals(result.x)
    blocks, a = [], 0
    for imp in impacts:
        blocks.append((a, a + imp.meas.size))
        a += imp.meas.size
    cov_all, _ = hac_covariance(jac, res, blocks, len(cols))
    cov = cov_all[:len(free), :len(free)]
    std_v = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    fitted = replace(law0, stiffness=float(math.exp(law_vec[0])),
                     exponent=float(law_vec[1]), restitution=float(law_vec[2]))
    value = {"stiffness": fitted.stiffness, "exponent": fitted.exponent,
             "restitution": fitted.restitution}
    estimates = {CONTACT_FIT[j]: value[CONTACT_FIT[j]] for j in free}
    stderr = {CONTACT_FIT[j]: float(std_v[k] * (fitted.stiffness if j == 0 else 1.0))
              for k, j in enumerate(free)}
    d = np.sqrt(np.clip(np.diag(cov), 1e-300, None))
    final_rms = prob.channel_rms(law_vec, states)
    residual_rms = dict(zip(CONTACT_CHANNELS, map(float, final_rms), strict=True))
    verdict = fit_verdict(residual_rms, dict(zip(CONTACT_CHANNELS, map(float, stated),
                                                 strict=True)),
                          advice=_ADVICE, sources=_SOURCES)
    speeds = []
    for imp, s in zip(impacts, states, strict=True):
        _, j1, j2, _ = ik.contact_force(imp.head, s[0], s[1], 0.0, 0.0, 0.0, 0.0)
        speeds.append(float(j1 * s[2] + j2 * s[3]))
    return ContactIdentification(
        covering=covering, law=fitted, fit=tuple(CONTACT_FIT[j] for j in free),
        estimates=estimates, stderr=stderr,
        initial={CONTACT_FIT[j]: {"stiffness": law0.stiffness, "exponent": law0.exponent,
                                  "restitution": law0.restitution}[CONTACT_FIT[j]]
                 for j in free},
        correlation=(cov / np.outer(d, d)).tolist(), covariance=cov.tolist(),
        residual_rms=residual_rms,
        initial_residual_rms=dict(zip(CONTACT_CHANNELS, map(float, initial_rms), strict=True)),
        noise_sigma=verdict.noise_sigma, noise_ratio=verdict.noise_ratio,
        lack_of_fit=verdict.lack_of_fit,
        warnings=verdict.warnings + (() if result.success else (
            f"the optimiser stopped before converging: {result.message}",)),
        impact_speed_m_s=tuple(speeds), n_runs=len(impacts),
        n_samples=sum(imp.meas.shape[0] for imp in impacts), evaluations=prob.evaluations,
        success=bool(result.success), message=str(result.message))
