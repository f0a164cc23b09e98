"""A calibration's own verdicts: which runs it holds out of the fit, and why activating it
needs forcing (a lack of fit, held-out runs predicted worse than by the nominal model)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from sqlalchemy.orm import Session

from vsl.identification import LACK_OF_FIT_RATIO, LACK_OF_FIT_TEST
from vsl_lab.db.models import Run
from vsl_lab.errors import Invalid
from vsl_lab.services.calibration_contact import holdout_problem


def holdout(session: Session, runs: list[Run], holdout_run_ids: list[int] | None,
            select_runs: Callable[[Session, str | None, list[int] | None], list[Run]],
            max_runs: int) -> tuple[list[Run], list[int]]:
    """All runs (the selection, then named held-out runs not in it, chosen by
    ``select_runs``) and the held-out ids:
    those named, else the last run when there are two or more (``[]``: hold none out)."""
    if holdout_run_ids is None:
        return runs, [runs[-1].id] if len(runs) >= 2 else []
    named = list(dict.fromkeys(holdout_run_ids))
    have = {r.id for r in runs}
    extra = [i for i in named if i not in have]
    if extra:
        try:
            runs = runs + select_runs(session, None, extra)
        except Invalid as exc:
            raise Invalid(f"holdout_run_ids: {exc.message}",
                          [{"path": "holdout_run_ids", "message": exc.message}]) from exc
        if len(runs) > max_runs:
            message = (f"{len(runs)} runs with the held-out ones; a calibration uses at most "
                       f"{max_runs}")
            raise Invalid(message, [{"path": "holdout_run_ids", "message": message}])
    if len(named) >= len(runs):
        message = ("every run would be held out: leave at least one run to fit (hold out "
                   "fewer, or select more runs)")
        raise Invalid(message, [{"path": "holdout_run_ids", "message": message}])
    return runs, named


def problems(result: dict[str, Any]) -> list[str]:
    """Why a completed calibration's own verdicts advise against activating it ([]: none):
    a lack of fit, held-out runs predicted worse than by the nominal model, or (a contact
    calibration) held-out impacts its law does not reproduce."""
    out = []
    if result.get("lack_of_fit"):
        bad = {c: r for c, r in (result.get("noise_ratio") or {}).items()
               if r is not None and r > LACK_OF_FIT_RATIO}
        out.append("its fit shows a lack of fit (" + ", ".join(
            f"{c}: residual {r:.3g}× the sensor noise" for c, r in bad.items())
            + f"; test: {result.get('lack_of_fit_test', LACK_OF_FIT_TEST)})")
    hold = result.get("holdout") or {}
    missed = holdout_problem(result)
    if missed is not None:
        out.append(missed)
    if hold.get("worse_than_nominal"):
        rms_c, rms_n = hold.get("rms_calibrated", {}), hold.get("rms_nominal", {})
        out.append(f"it predicts the held-out run(s) {hold.get('run_ids')} worse than the "
                   "nominal model (" + ", ".join(
                       f"{c}: RMS {rms_c[c]:.3g} against {rms_n[c]:.3g}"
                       for c in hold.get("worse_channels", [])) + ")")
    return out
