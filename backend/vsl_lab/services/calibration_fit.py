"""A calibration's fit view: each run as measured, and as the nominal and the calibrated model
predict it — simulated once per (calibration, run) and stored, then served from the store.

Re-simulating a run costs about a second of CPU (holding the GIL) for each model; done per
request, one viewer token looping on ``GET /calibrations/{id}/fit`` held back every other
request of the process, E-STOP's among them. The predictions are computed by the worker when
the calibration completes (or, for a calibration made before, on the first request: once per
process at a time, whoever asks) and stored in the artifact store under
``calibration_fits/``, beside the run series; a request then reads them and decimates.

A stored prediction carries a fingerprint of what it was computed from (the calibration's
model, the run's sample count and sample rate): a database restored from an older backup that
reuses ids never serves another calibration's predictions.
"""

from __future__ import annotations

import hashlib
import io
import json
import logging
import threading
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Any

import numpy as np
from sqlalchemy.orm import Session

from vsl.identify import MEASURED_CHANNELS, resimulate
from vsl.params import RigParams
from vsl.sim import CHANNELS, Imperfections, MotionResult
from vsl.twin import RigModel
from vsl_lab.db.models import Calibration, Run
from vsl_lab.errors import Conflict, Invalid, NotFound
from vsl_lab.services.artifacts import SeriesStore
from vsl_lab.services.recorded import load_motion_result

log = logging.getLogger("vsl_lab.calibration")
FITS_DIR = "calibration_fits"
"""Where the predictions go, under the artifact store's root (outside ``kind=*/run_id=*``, so
the series sweep and backups of run series never take them for runs)."""


@dataclass(frozen=True)
class Predictions:
    """Both models' predictions of one run's measured channels (:data:`MEASURED_CHANNELS`)."""

    nominal: np.ndarray
    """(samples, channels) as the nominal model predicts them; channel units."""
    calibrated: np.ndarray
    """(samples, channels) as the calibration's model predicts them; channel units."""
    computed_at: datetime
    """When they were simulated (UTC)."""


def fingerprint(cal: Calibration, run: Run) -> str:
    """What the predictions of ``run`` under ``cal`` depend on, hashed."""
    basis = json.dumps({"calibration": cal.id, "model": cal.model, "run": run.id,
                        "n_samples": run.n_samples, "rate_hz": run.sample_rate_hz,
                        "channels": list(MEASURED_CHANNELS)}, sort_keys=True, default=str)
    return hashlib.sha256(basis.encode()).hexdigest()


def simulate(cal: Calibration, run_id: int, recorded: MotionResult) -> Predictions:
    """Re-simulate ``recorded`` on the nominal model and on ``cal``'s (the expensive part)."""
    assert cal.model is not None
    model = RigModel.from_dict(cal.model)
    nominal = resimulate(recorded, RigParams(), Imperfections())
    after = resimulate(recorded, model.params, model.apply(recorded.experiment).imperfections)
    if nominal is None or after is None:
        raise Conflict(f"run {run_id} cannot be re-simulated on one of the models")
    cols = [CHANNELS.index(c) for c in MEASURED_CHANNELS]
    return Predictions(np.ascontiguousarray(nominal[:, cols]),
                       np.ascontiguousarray(after[:, cols]), datetime.now(UTC))


class FitStore:
    """The stored predictions, and the computation of a missing one: one at a time per
    (calibration, run) in this process, so that concurrent first requests simulate once."""

    def __init__(self, store: SeriesStore) -> None:
        self.store = store
        self.computed = 0
        """How many predictions this process simulated (the rest were read)."""
        self._guard = threading.Lock()
        self._busy: dict[tuple[int, int], threading.Lock] = {}

    def path(self, cal_id: int, run_id: int) -> str:
        return (f"{self.store.root}/{FITS_DIR}/calibration_id={int(cal_id)}/"
                f"run_id={int(run_id)}.npz")

    def read(self, cal: Calibration, run: Run) -> Predictions | None:
        """The stored predictions, or None (none stored, or stored from something else)."""
        try:
            raw = self.store.fs.cat_file(self.path(cal.id, run.id))
        except FileNotFoundError:
            return None
        with np.load(io.BytesIO(raw), allow_pickle=False) as npz:
            if str(npz["fingerprint"]) != fingerprint(cal, run):
                return None
            return Predictions(npz["nominal"], npz["calibrated"],
                               datetime.fromisoformat(str(npz["computed_at"])))

    def write(self, cal: Calibration, run: Run, found: Predictions) -> None:
        buf = io.BytesIO()
        np.savez(buf, nominal=found.nominal, calibrated=found.calibrated,
                 computed_at=np.array(found.computed_at.isoformat()),
                 fingerprint=np.array(fingerprint(cal, run)))
        with self.store._create(self.path(cal.id, run.id)) as f:
            f.write(buf.getvalue())

    def get(self, cal: Calibration, run: Run, recorded: MotionResult) -> Predictions:
        """The stored predictions, simulated and stored first if they are missing."""
        key = (cal.id, run.id)
        with self._guard:
            lock = self._busy.setdefault(key, threading.Lock())
        with lock:
            found = self.read(cal, run)
            if found is None:
                found = simulate(cal, run.id, recorded)
                with self._guard:
                    self.computed += 1
                log.info("calibration %s: simulated the fit of run %s", cal.id, run.id)
                try:
                    self.write(cal, run, found)
                except OSError:  # served anyway; the next request tries to store it again
                    log.warning("could not store the fit of calibration %s run %s", cal.id,
                                run.id, exc_info=True)
        with self._guard:
            if self._busy.get(key) is lock and not lock.locked():
                del self._busy[key]
        return found


def view(session: Session, fits: FitStore, cal: Calibration, run_id: int,
         max_points: int = 2000) -> dict[str, Any]:
    """Measured against model for one of the calibration's runs: each measured channel as
    recorded, as the nominal model and as the calibrated model predict it, and the residual
    (measured − calibrated), decimated to at most ``max_points`` samples."""
    if run_id not in cal.run_ids:  # fitted and held-out runs alike
        raise Invalid(f"run {run_id} is not one of calibration {cal.id}'s runs {cal.run_ids}",
                      [{"path": "run_id", "message": f"one of {cal.run_ids}"}])
    if cal.status != "completed" or not cal.model:
        raise Conflict(f"calibration {cal.id} is {cal.status}: nothing to compare yet")
    run = session.get(Run, run_id)
    if run is None:
        raise NotFound(f"run {run_id} was deleted")
    recorded = load_motion_result(session, fits.store, run)
    found = fits.get(cal, run, recorded)
    n = recorded.data.shape[0]
    step = max(1, -(-n // max_points))
    t = (np.arange(n) / recorded.sample_rate_hz)[::step]
    channels = {}
    for j, c in enumerate(MEASURED_CHANNELS):
        meas = np.asarray(recorded.data[:, CHANNELS.index(c)], dtype=np.float64)
        nominal, after = found.nominal[:, j], found.calibrated[:, j]
        channels[c] = {"measured": meas[::step].tolist(), "nominal": nominal[::step].tolist(),
                       "calibrated": after[::step].tolist(),
                       "residual": (meas - after)[::step].tolist(),
                       "rms_nominal": float(np.sqrt(np.mean((meas - nominal) ** 2))),
                       "rms_calibrated": float(np.sqrt(np.mean((meas - after) ** 2)))}
    return {"calibration_id": cal.id, "run_id": run_id, "t_s": t.tolist(), "decimate": step,
            "computed_at": found.computed_at, "channels": channels}


def precompute(session: Session, fits: FitStore, cal: Calibration) -> None:
    """Simulate and store the fit of each of ``cal``'s runs (the worker, as it completes);
    a run that cannot be simulated is left to its first request, which says why."""
    for run_id in cal.run_ids:
        run = session.get(Run, run_id)
        if run is None:
            continue
        try:
            fits.get(cal, run, load_motion_result(session, fits.store, run))
        except (Conflict, Invalid, OSError, ValueError):
            log.warning("calibration %s: the fit of run %s was not stored", cal.id, run_id,
                        exc_info=True)
