"""Score a calibrated rig model on held-out runs beside the nominal model (beyond the paper).

A calibration judged on the runs it was fitted to says little: :func:`score_holdout`
re-simulates runs the fit never saw (excitation or the paper's motion test) on the calibrated
and on the nominal model, as :func:`vsl.identify.identify` compares a run (the run's
controller, reading its recorded tip deflection; unfitted plant imperfections at their
defaults), and reports the prediction error per channel of each. A calibration that predicts
some channel worse than the nominal model, by more than :data:`WORSE_TOLERANCE`, is flagged.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from vsl._validate import InvalidParameter
from vsl.identification import MEASURED_CHANNELS
from vsl.identify import resimulate
from vsl.params import RigParams
from vsl.sim import CHANNELS, Imperfections, MotionResult
from vsl.twin import RigModel

WORSE_TOLERANCE = 0.05
"""A channel is predicted worse when the calibrated RMS exceeds (1 + this) × the nominal's."""


@dataclass(frozen=True)
class HoldoutScore:
    """Prediction error on held-out runs, calibrated against nominal."""

    n_runs: int
    rms_calibrated: dict[str, float]
    """RMS of measured − calibrated prediction per channel over the runs [channel units]."""
    rms_nominal: dict[str, float]
    """The same for the nominal model [channel units]."""
    worse_channels: tuple[str, ...]
    """Channels the calibrated model predicts worse than the nominal one (see the tolerance)."""

    @property
    def worse_than_nominal(self) -> bool:
        """True when some channel is predicted worse than by the nominal model."""
        return bool(self.worse_channels)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready description."""
        return {"n_runs": self.n_runs, "rms_calibrated": self.rms_calibrated,
                "rms_nominal": self.rms_nominal, "worse_channels": list(self.worse_channels),
                "worse_than_nominal": self.worse_than_nominal,
                "tolerance": WORSE_TOLERANCE}


def _rms(runs: Sequence[MotionResult], model: RigModel, channels: Sequence[str]) -> list[float]:
    cols = [CHANNELS.index(c) for c in channels]
    sq, n = np.zeros(len(cols)), 0
    for i, run in enumerate(runs):
        imp = replace(Imperfections(), **dict(model.imperfections))  # type: ignore[arg-type]
        data = resimulate(run, model.params, imp, default_controller=RigParams())
        if data is None:
            raise InvalidParameter("runs", f"held-out run {i} cannot be re-simulated on the "
                                   "model (it diverges, or the run was stopped by the "
                                   "supervisor)")
        meas = np.asarray(run.data, dtype=np.float64)[:, cols]
        sq += np.sum((data[:, cols] - meas) ** 2, axis=0)
        n += meas.shape[0]
    return [float(v) for v in np.sqrt(sq / n)]


def score_holdout(runs: Sequence[MotionResult], model: RigModel,
                  nominal: RigModel | None = None,
                  channels: Sequence[str] = MEASURED_CHANNELS) -> HoldoutScore:
    """Prediction RMS per channel of ``runs`` by ``model`` and by ``nominal`` (default: the
    nominal rig, ``RigModel()``)."""
    runs = list(runs)
    if not runs:
        raise InvalidParameter("runs", "score_holdout needs at least one held-out run")
    for c in channels:
        if c not in CHANNELS:
            raise InvalidParameter("channels", f"unknown channel {c!r}; one of {CHANNELS}")
    after = _rms(runs, model, channels)
    before = _rms(runs, RigModel() if nominal is None else nominal, channels)
    worse = tuple(c for c, a, b in zip(channels, after, before, strict=True)
                  if a > (1.0 + WORSE_TOLERANCE) * b)
    return HoldoutScore(len(runs), dict(zip(channels, after, strict=True)),
                        dict(zip(channels, before, strict=True)), worse)
