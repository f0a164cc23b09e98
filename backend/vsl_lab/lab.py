"""The running lab: database, event bus, rig, worker and viewer, wired from the settings.

One class for the three kinds of process (``Lab.role``): ``serve`` (the API, one worker and
the 3D viewer: the default), ``api`` (the API and dashboard only; the rigs are the live
workers', reached through the database) and ``worker`` (one worker and its rig, no API).
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from concurrent.futures import Executor, ProcessPoolExecutor
from typing import Literal

from sqlalchemy import Engine

from vsl_lab.db.engine import make_engine, make_sessionmaker
from vsl_lab.db.migrate import upgrade
from vsl_lab.rig import Rig, RigLimits, SimulatedRig
from vsl_lab.services import (
    calibration,
    calibration_fit,
    fleet,
    leases,
    pending_batches,
)
from vsl_lab.services.artifacts import SeriesStore
from vsl_lab.services.auth import FailureLimiter, ensure_bootstrap_token
from vsl_lab.services.campaigns import CampaignDriver, Gate
from vsl_lab.services.compute import DaskCompute
from vsl_lab.services.events import EventBus
from vsl_lab.services.execution import SafetyPolicy
from vsl_lab.services.fleet import FleetRig
from vsl_lab.services.interlock_pool import interlock_executor
from vsl_lab.services.validation import ActiveModel, RunBounds
from vsl_lab.services.worker import Worker, WorkerConfig, recover_interrupted
from vsl_lab.settings import Settings
from vsl_lab.viewer import Viewer, start_viewer

log = logging.getLogger("vsl_lab")


def make_rig(settings: Settings, models: Callable[[], ActiveModel]) -> Rig:
    if settings.rig == "sim":  # the twin: the active calibration's plant, if one is active
        return SimulatedRig(model=lambda: models().model)
    from vsl_lab.rig.bridge import bridged_rig_from_settings

    return bridged_rig_from_settings(settings)  # needs the rig secret (ValueError otherwise)


Role = Literal["serve", "api", "worker"]
HOUSEKEEPING_S = 1.0
"""How often every process recovers the items of dead workers [s]."""
CAMPAIGN_ROUND_S = 0.5
"""How often an API process steps the live campaigns (tells ended trials, proposes) [s]."""


class Lab:
    """Everything a request or the worker needs; created once per process."""

    def __init__(self, settings: Settings, role: Role = "serve") -> None:
        self.settings = settings
        self.role: Role = role
        upgrade(settings.database_url, artifacts_url=settings.series_url)
        self.engine: Engine = make_engine(settings.database_url, settings.busy_timeout_ms,
                                          settings.sqlite_max_pages)
        self.factory = make_sessionmaker(self.engine)
        fleet.check_connection_budget(self.engine)  # PostgreSQL: pools vs max_connections
        self.series = SeriesStore(settings.series_url)
        self.fits = calibration_fit.FitStore(self.series)
        """Calibrations' fit views, simulated once and stored."""
        self.bus = EventBus(self.factory)
        self.models = calibration.ModelCache(self.factory)
        """This lab's view of the active calibration: the interlock's and the twin's model."""
        interrupted = recover_interrupted(self.factory, bus=self.bus)
        if interrupted:
            log.warning("marked %d run(s) interrupted: their worker had stopped", interrupted)
        self.run_bounds = RunBounds(settings.max_run_duration_s, settings.max_samples_per_run,
                                    settings.max_submission_run_s)
        self.safety_policy = SafetyPolicy(settings.hic_max, settings.speed_margin,
                                          self.run_bounds)
        """The safety settings every item is checked against at its start (at the rig's
        limits then)."""
        self.rig: Rig
        self.worker: Worker | None = None
        """This process's worker (None in an ``api`` process)."""
        if role == "api":
            limits = SimulatedRig().limits if settings.rig == "sim" else RigLimits()
            self.rig = FleetRig(self.factory, limits)
        else:
            self.rig = make_rig(settings, self.models)
            self.worker = Worker(self.factory, self.rig, self.bus, self.safety_policy,
                                 WorkerConfig(settings.chunk_seconds, settings.rig,
                                              exclusive_rig=settings.rig != "sim",
                                              lease_s=settings.worker_lease_s,
                                              estop_timeout_s=settings.estop_timeout_s),
                                 store=self.series, models=self.models)
            self.worker.handlers[calibration.KIND] = calibration.run_job
        self.viewer: Viewer | None = None
        self.bootstrap_secret = (ensure_bootstrap_token(self.factory, settings.bootstrap_token)
                                 if role != "worker" else None)
        self.limiter = FailureLimiter(settings.signin_failures_per_minute, 60.0)
        self._stopping = threading.Event()
        self._housekeeper: threading.Thread | None = None
        self.compute: DaskCompute | None = None
        """The Dask cluster that runs simulated items (``VSL_LAB_COMPUTE``), once started."""
        self._interlock_pool: ProcessPoolExecutor | None = None
        self._pool_lock = threading.Lock()
        pending_batches.fail_orphans(self.factory)
        self.batch_checks = pending_batches.BatchChecks(
            self.factory, self.bus, self.rig.limits, settings.hic_max, self.run_bounds,
            self.interlock_executor, self._notify_worker, self.models)
        self.campaigns: CampaignDriver | None = None
        """Drives the live campaigns (in the processes that serve the API)."""
        if role != "worker":
            self.campaigns = CampaignDriver(
                self.factory, self.bus,
                Gate(self.rig.limits, settings.hic_max, self.run_bounds, self.models),
                self._notify_worker)
        self._campaigner: threading.Thread | None = None

    def interlock_executor(self) -> Executor | None:
        """The process pool of the interlock's batch predictions, started on first use
        (``VSL_LAB_INTERLOCK_WORKERS``; None when set to 1: predict in the caller's thread)."""
        if self.settings.interlock_workers == 1:
            return None
        with self._pool_lock:
            if self._interlock_pool is None:
                self._interlock_pool = interlock_executor(self.settings.interlock_workers or None)
            return self._interlock_pool

    def _notify_worker(self) -> None:
        if self.worker is not None:
            self.worker.notify()

    def start(self) -> None:
        if self.worker is not None:
            self.worker.register()  # a bridged rig already driven by a live worker: RigTaken
        if self.settings.viewer_enabled and self.role == "serve":
            self.viewer = start_viewer(self)
            if self.viewer is not None and self.worker is not None:
                self.worker.observer = self.viewer.on_samples
        if self.worker is not None and self.settings.compute and self.settings.rig == "sim":
            self.compute = DaskCompute.from_settings(self.settings)
            self.worker.compute = self.compute
        if self.worker is not None:
            self.worker.start()
        self._housekeeper = threading.Thread(target=self._housekeeping, daemon=True,
                                             name="vsl-lab-housekeeping")
        self._housekeeper.start()
        if self.campaigns is not None:
            self._campaigner = threading.Thread(target=self._drive_campaigns, daemon=True,
                                                name="vsl-lab-campaigns")
            self._campaigner.start()

    def _drive_campaigns(self) -> None:
        """Step the live campaigns (``services.campaigns``), in a thread of their own so
        that a round's interlock predictions never delay the recovery of dead workers."""
        assert self.campaigns is not None
        while not self._stopping.wait(CAMPAIGN_ROUND_S):
            try:
                self.campaigns.round()
            except Exception:  # a locked database, say: next round
                log.debug("campaign round failed", exc_info=True)

    def _housekeeping(self) -> None:
        """Recover the items of dead workers, whichever process notices first."""
        rounds = 0
        while not self._stopping.wait(HOUSEKEEPING_S):
            try:
                own = self.worker.worker_id if self.worker is not None else None
                n = recover_interrupted(self.factory, exclude=own, bus=self.bus)
                if n:
                    log.warning("marked %d run(s) interrupted: their worker had stopped", n)
                pending_batches.fail_orphans(self.factory)
                rounds += 1
                if rounds % 3600 == 0:
                    leases.forget_old(self.factory)
            except Exception:  # a locked database, say: next round
                log.debug("housekeeping failed", exc_info=True)

    def stop(self) -> None:
        self._stopping.set()
        if self.worker is not None:
            self.worker.stop()
        if self.compute is not None and self.worker is not None:
            self.compute.shutdown(self.worker)
        if self._housekeeper is not None:
            self._housekeeper.join(5.0)
        if self._campaigner is not None:
            self._campaigner.join(30.0)  # its round may be queueing a trial
        if self.viewer is not None:
            self.viewer.stop()
        if self._interlock_pool is not None:
            self._interlock_pool.shutdown(wait=False, cancel_futures=True)
        pending_batches.stop(self.batch_checks)  # before the database closes under them
        self.rig.close()
        self.engine.dispose()
