"""Check an identified contact law on impacts the fit did not see (beyond the paper).

:func:`check_contact_holdout` re-simulates each held-out impact's experiment with the law — the
whole run, approach and controller included, as the lab's interlock predicts a submitted
impact (:func:`vsl.impact.simulate_impact`) — and compares the two figures the interlock and
the paper judge an impact by, the peak contact force and the HIC15, with the recorded run's.

"Within their noise": the predicted run is recorded through the sensors (``replicates`` draws
of :func:`vsl.impact_sensors.measure_impact`), which gives the mean a noisy recording would
show (the peak of a noisy force is biased up) and its spread; the law's own uncertainty (the
fit's covariance, propagated by finite differences) is added in quadrature. A figure whose
|recorded − predicted| exceeds :data:`HOLDOUT_RATIO` × that σ is not reproduced.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from vsl._validate import InvalidParameter
from vsl.contact import ContactLaw
from vsl.identify_contact import ContactIdentification
from vsl.impact import ImpactResult, simulate_impact
from vsl.impact_sensors import ImpactSensorNoise, measure_impact
from vsl.params import RigParams
from vsl.safety import G_PAPER, hic

HOLDOUT_RATIO = 3.0
"""A held-out figure is reproduced when |recorded − predicted| ≤ this × its σ (3σ: a correct
law fails one of four figures by chance about once in a hundred held-out impacts; a wrong one,
such as the uncalibrated law under a 30 % stiffer contact, misses by tens of σ)."""
FIGURES = ("peak_force_n", "hic15")


def figures(run: ImpactResult) -> dict[str, float]:
    """Peak contact force [N] and HIC15 [-] of a run's recorded channels."""
    force = np.asarray(run.contact_force_n, dtype=np.float64)
    accel_g = np.abs(np.asarray(run.head_accel_m_s2, dtype=np.float64)) / G_PAPER
    return {"peak_force_n": float(np.max(force)),
            "hic15": float(hic(accel_g, run.sample_rate_hz).value)}


@dataclass(frozen=True)
class HeldOutFigure:
    """One figure of one held-out impact."""

    recorded: float
    predicted: float
    """The mean a noisy recording of the predicted run shows."""
    sigma: float
    """√(recording noise² + the law's uncertainty²) of the prediction."""

    @property
    def ratio(self) -> float:
        """|recorded − predicted| / σ."""
        return abs(self.recorded - self.predicted) / self.sigma

    @property
    def reproduced(self) -> bool:
        return self.ratio <= HOLDOUT_RATIO


@dataclass(frozen=True)
class ContactHoldout:
    """The held-out impacts' figures, recorded against predicted."""

    impacts: tuple[dict[str, HeldOutFigure], ...]

    @property
    def reproduced(self) -> bool:
        """True when every figure of every held-out impact is reproduced."""
        return all(f.reproduced for imp in self.impacts for f in imp.values())

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready description."""
        return {"reproduced": self.reproduced, "ratio_bound": HOLDOUT_RATIO,
                "impacts": [{name: {"recorded": f.recorded, "predicted": f.predicted,
                                    "sigma": f.sigma, "ratio": f.ratio,
                                    "reproduced": f.reproduced}
                             for name, f in imp.items()} for imp in self.impacts]}


def _law_at(law: ContactLaw, names: Sequence[str], values: np.ndarray) -> ContactLaw:
    v = dict(zip(names, values, strict=True))
    return replace(law, stiffness=math.exp(v["stiffness"]) if "stiffness" in v else law.stiffness,
                   exponent=float(v.get("exponent", law.exponent)),
                   restitution=float(v.get("restitution", law.restitution)))


def check_contact_holdout(runs: Sequence[ImpactResult],
                          identified: ContactIdentification | ContactLaw, *,
                          params: RigParams | None = None,
                          sensors: ImpactSensorNoise | None = None,
                          replicates: int = 64, seed: int = 0) -> ContactHoldout:
    """Peak force and HIC15 of each held-out run, recorded against predicted by the law
    (an identification's law and covariance, or a bare law: no uncertainty of its own)."""
    runs = list(runs)
    if not runs:
        raise InvalidParameter("runs", "check_contact_holdout needs at least one held-out run")
    if replicates < 2:
        raise InvalidParameter("replicates", f"replicates must be ≥ 2, got {replicates}")
    params = RigParams() if params is None else params
    sensors = ImpactSensorNoise() if sensors is None else sensors
    if isinstance(identified, ContactIdentification):
        law, names = identified.law, list(identified.fit)
        cov = np.asarray(identified.covariance, dtype=np.float64)
    else:
        law, names, cov = identified, [], np.zeros((0, 0))
    center = np.array([math.log(law.stiffness) if n == "stiffness" else getattr(law, n)
                       for n in names])
    out = []
    for i, run in enumerate(runs):
        if run.experiment.covering != (identified.covering if isinstance(
                identified, ContactIdentification) else run.experiment.covering):
            raise InvalidParameter("runs", f"runs[{i}] struck with the "
                                   f"{run.experiment.covering!r} covering, not the law's")
        exp = replace(run.experiment, contact=law)
        predicted = simulate_impact(exp, params)
        rng = np.random.default_rng(seed + i)
        draws = [figures(measure_impact(predicted, sensors, int(rng.integers(2**31))))
                 for _ in range(replicates)]
        clean = figures(predicted)
        grad = []
        for k, n in enumerate(names):  # the law's uncertainty, by finite differences
            h = 1e-3 * (1.0 if n == "stiffness" else max(abs(center[k]), 1.0))
            step = center.copy()
            step[k] += h
            moved = figures(simulate_impact(replace(exp, contact=_law_at(law, names, step)),
                                            params))
            grad.append([(moved[f] - clean[f]) / h for f in FIGURES])
        g = np.asarray(grad).reshape(len(names), len(FIGURES))
        param_var = np.einsum("pf,pq,qf->f", g, cov, g) if names else np.zeros(len(FIGURES))
        recorded = figures(run)
        found = {}
        for j, f in enumerate(FIGURES):
            values = np.array([d[f] for d in draws])
            sigma = math.sqrt(float(np.var(values, ddof=1)) + max(float(param_var[j]), 0.0))
            sigma = max(sigma, 1e-6 * abs(recorded[f]), 1e-12)  # float32 records, exact data
            found[f] = HeldOutFigure(recorded[f], float(np.mean(values)), sigma)
        out.append(found)
    return ContactHoldout(tuple(out))


__all__ = ["FIGURES", "HOLDOUT_RATIO", "ContactHoldout", "HeldOutFigure",
           "check_contact_holdout", "figures"]
