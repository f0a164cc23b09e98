"""A stored motion or excitation run read back as the core's :class:`MotionResult`."""

from __future__ import annotations

import numpy as np
from pydantic import TypeAdapter
from sqlalchemy.orm import Session

from vsl.params import RigParams
from vsl.sim import CHANNELS, MotionExperiment, MotionResult, motion_metrics
from vsl.stepper import MotionStepper
from vsl_lab.db.models import Run
from vsl_lab.errors import Invalid
from vsl_lab.services.artifacts import SeriesStore
from vsl_lab.specs import ExperimentSpec, to_core

SPEC = TypeAdapter(ExperimentSpec)


def load_motion_result(session: Session, store: SeriesStore, run: Run) -> MotionResult:
    """A stored motion or excitation run as the core's :class:`MotionResult` (its controller
    built on the nominal rig, as the lab's rigs build it)."""
    exp = to_core(SPEC.validate_python(run.spec))
    if not isinstance(exp, MotionExperiment):
        raise Invalid(f"run {run.id} is not a motion run")
    missing = [c for c in CHANNELS if c not in (run.channels or [])]
    if missing:
        raise Invalid(f"run {run.id} lacks channels {missing}")
    data = store.read_all(run.kind, run.id, run.n_samples, CHANNELS)
    traj = MotionStepper(exp).trajectory
    return MotionResult(exp, traj, run.sample_rate_hz, np.asarray(data, dtype=np.float32),
                        motion_metrics(np.asarray(data, dtype=np.float64), traj),
                        controller_params=RigParams())
