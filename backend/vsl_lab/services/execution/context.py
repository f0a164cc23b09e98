"""What one item needs to run (:class:`RunContext`) and what a job handler may use
(:class:`JobContext`): values passed explicitly, not a worker to reach into."""

from __future__ import annotations

from dataclasses import dataclass

from sqlalchemy.orm import Session, sessionmaker

from vsl_lab.services.artifacts import SeriesStore
from vsl_lab.services.events import EventBus
from vsl_lab.services.execution.policy import SafetyPolicy
from vsl_lab.services.validation import NOMINAL, ActiveModel


@dataclass(frozen=True)
class RunContext:
    """What the pipeline needs to check and run one experiment: a picklable value (a cluster
    task gets one), fixed when the item starts (or, on a cluster, is handed out)."""

    policy: SafetyPolicy
    """The safety settings, at the rig's limits."""
    model: ActiveModel = NOMINAL
    """The active calibration: the interlock's model and the simulated plant, read once so that
    the check, the limit, the plant and the run's record agree."""
    chunk_seconds: float = 0.25
    """Seconds of samples per block the rig sends (and per chunk the sink stores) [s]."""


@dataclass(frozen=True)
class JobContext:
    """What a handler of a queued job that is no experiment (e.g. a calibration) may use: the
    database, the event bus and the series store."""

    factory: sessionmaker[Session]
    bus: EventBus
    store: SeriesStore
