"""Contact calibrations: a covering's contact law identified from stored impact runs.

A calibration of kind ``contact`` selects completed impact runs of one covering, fits the
Hunt–Crossley law (:func:`vsl.identify_contact.identify_contact`: stiffness, exponent,
restitution) on the arm of the active motion calibration (or the nominal one), and checks the
law on held-out impacts' peak force and HIC15 (:func:`vsl.contact_holdout.check_contact_holdout`).
Its model is ``{"contacts": {covering: law}}``: once active, the interlock predicts impacts of
that covering with it *as well as* with the nominal law — a spec must pass both, so an
identified law can tighten the interlock, never loosen it.

The calibration's kind and covering are kept in its ``result`` (from its creation on), so no
column was added for them.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
from pydantic import TypeAdapter
from sqlalchemy import select
from sqlalchemy.orm import Session

from vsl.contact import CONTACTS
from vsl.contact_holdout import HOLDOUT_RATIO, check_contact_holdout
from vsl.identify_contact import CONTACT_FIT, identify_contact
from vsl.impact import IMPACT_CHANNELS, ImpactExperiment, ImpactMetrics, ImpactResult
from vsl.params import RigParams
from vsl.twin import RigModel
from vsl_lab import filters
from vsl_lab.db.models import Run
from vsl_lab.errors import Invalid
from vsl_lab.services.artifacts import SeriesStore
from vsl_lab.specs import ExperimentSpec, to_core

KIND = "contact"
"""The ``kind`` of a contact calibration (a motion calibration's is ``motion``)."""
SPEC = TypeAdapter(ExperimentSpec)


def check_fit(fit: list[str] | None) -> list[str]:
    """The law's parameters to fit (default: all of :data:`CONTACT_FIT`)."""
    names = list(dict.fromkeys(fit if fit is not None else CONTACT_FIT))
    bad = [n for n in names if n not in CONTACT_FIT]
    if bad or not names:
        message = (f"a contact calibration fits some of {list(CONTACT_FIT)}; got "
                   f"{bad or names}")
        raise Invalid(message, [{"path": "fit", "message": message}])
    return names


def check_covering(covering: str | None) -> str:
    if covering not in CONTACTS:
        message = (f"a contact calibration needs the covering whose law it fits: one of "
                   f"{sorted(CONTACTS)}, got {covering!r}")
        raise Invalid(message, [{"path": "covering", "message": message}])
    return covering


def select_runs(covering: str, max_runs: int) -> Callable[[Session, str | None,
                                                            list[int] | None], list[Run]]:
    """A run selector (as ``calibration_verdict.holdout`` takes it) of completed impact runs
    of ``covering`` that kept all their samples."""

    def select_impacts(session: Session, filter_text: str | None,
                       run_ids: list[int] | None) -> list[Run]:
        path = "run_ids" if run_ids else "filter"
        if run_ids:
            found = [session.get(Run, i) for i in dict.fromkeys(run_ids)]
            missing = [i for i, r in zip(dict.fromkeys(run_ids), found, strict=True)
                       if r is None]
            if missing:
                raise Invalid(f"no runs {missing}", [{"path": "run_ids",
                                                      "message": f"unknown run ids {missing}"}])
            runs = [r for r in found if r is not None]
        else:
            query = select(Run).where(Run.kind == "impact", Run.status == "completed",
                                      Run.n_samples > 0, Run.covering == covering)
            cond = filters.parse(filter_text or "")
            if cond is not None:
                query = query.where(cond)
            runs = list(session.scalars(query.order_by(Run.id).limit(max_runs + 1)))
        if not runs:
            message = (f"no completed impact run with the {covering!r} covering and all its "
                       "samples matches")
            raise Invalid(message, [{"path": path, "message": message}])
        if len(runs) > max_runs:
            message = (f"more than {max_runs} runs match; a calibration uses at most "
                       f"{max_runs}: narrow the filter")
            raise Invalid(message, [{"path": path, "message": message}])
        for r in runs:
            problem = None
            if r.kind != "impact":
                problem = f"run {r.id} is a {r.kind} run; a contact calibration uses impact runs"
            elif r.covering != covering:
                problem = (f"run {r.id} struck with the {r.covering!r} covering, not "
                           f"{covering!r}: calibrate each covering on its own runs")
            elif r.status != "completed" or not r.n_samples:
                problem = f"run {r.id} is {r.status} with {r.n_samples} samples"
            elif r.gaps:
                problem = f"run {r.id} lost samples on the rig link ({len(r.gaps)} gap(s))"
            if problem:
                raise Invalid(problem, [{"path": path, "message": problem}])
        return runs

    return select_impacts


def load_impact_result(session: Session, store: SeriesStore, run: Run) -> ImpactResult:
    """A stored impact run as the core's :class:`ImpactResult` (times relative to its first
    contact; the metrics the fit reads from the stored ones)."""
    exp = to_core(SPEC.validate_python(run.spec))
    if not isinstance(exp, ImpactExperiment):
        raise Invalid(f"run {run.id} is not an impact run")
    missing = [c for c in IMPACT_CHANNELS if c not in (run.channels or [])]
    if missing:
        raise Invalid(f"run {run.id} lacks channels {missing}")
    data = np.asarray(store.read_all(run.kind, run.id, run.n_samples, IMPACT_CHANNELS),
                      dtype=np.float32)
    extra = run.metrics_extra or {}
    metrics = ImpactMetrics(
        hic15=run.hic15 or 0.0, hic15_first_phase=run.hic15_first_phase or 0.0,
        peak_force_n=run.peak_force_n or 0.0, peak_head_accel_g=run.peak_head_accel_g or 0.0,
        impact_speed_m_s=float(extra.get("impact_speed_measured_m_s") or 0.0),
        k_link_n_per_m=float(extra.get("k_link_n_per_m") or math.nan),
        phases_s=tuple((float(a), float(b)) for a, b in extra.get("phases_s") or []),
        torque_cut_s=extra.get("torque_cut_s"), torque_cut_by=extra.get("torque_cut_by"))
    return ImpactResult(exp, run.sample_rate_hz, float(extra.get("t0_s") or 0.0), 0.0, data,
                        metrics)


def fit(loaded: dict[int, ImpactResult], run_ids: list[int], held: list[int], names: list[str],
        covering: str, params: RigParams) -> tuple[dict[str, Any], dict[str, Any]]:
    """Fit the law on the runs not held out, check it on the held-out ones; returns the
    calibration's result and model."""
    runs = [loaded[i] for i in run_ids if i not in held]
    found = identify_contact(runs, covering, fit=names, params=params)
    holdout = None
    if held:
        check = check_contact_holdout([loaded[i] for i in held], found, params=params)
        holdout = {"run_ids": held, **check.to_dict()}
    summary = {**found.to_dict(), "kind": KIND,
               "lack_of_fit_test": "per channel, RMS(measured − model) / σ > 2 ⇒ lack of fit; "
                                   "σ: the impact sensors' stated noise",
               "holdout_test": f"peak force and HIC15 of each held-out impact within "
                               f"{HOLDOUT_RATIO:g} σ of the law's prediction",
               "holdout": holdout}
    return summary, RigModel(contacts={covering: found.law}).to_dict()


def holdout_problem(result: dict[str, Any]) -> str | None:
    """Why a contact calibration's held-out check advises against activating it (or None)."""
    hold = result.get("holdout") or {}
    if hold.get("reproduced", True):
        return None
    missed = [f"run {rid} {name}: recorded {f['recorded']:.4g}, predicted "
              f"{f['predicted']:.4g} ({f['ratio']:.3g} σ)"
              for rid, imp in zip(hold.get("run_ids", []), hold.get("impacts", []), strict=False)
              for name, f in imp.items() if not f.get("reproduced")]
    return ("its law does not reproduce the held-out impacts within "
            f"{hold.get('ratio_bound', HOLDOUT_RATIO):g} σ (" + "; ".join(missed) + ")")
