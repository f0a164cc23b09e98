"""The running lab: database, event bus, rig, worker and viewer, wired from the settings."""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING

from sqlalchemy import Engine

from vsl_lab.db.engine import make_engine, make_sessionmaker
from vsl_lab.db.migrate import upgrade
from vsl_lab.rig import Rig, SimulatedRig
from vsl_lab.services import artifacts
from vsl_lab.services.artifacts import SeriesStore
from vsl_lab.services.auth import FailureLimiter, ensure_bootstrap_token
from vsl_lab.services.events import EventBus
from vsl_lab.services.validation import RunBounds
from vsl_lab.services.worker import Worker, recover_interrupted
from vsl_lab.settings import Settings

if TYPE_CHECKING:
    from vsl_lab.viewer import Viewer

log = logging.getLogger("vsl_lab")


def make_rig(settings: Settings) -> Rig:
    if settings.rig == "sim":
        return SimulatedRig()
    from vsl_lab.rig.bridge import bridged_rig_from_settings

    return bridged_rig_from_settings(settings)  # needs the rig secret (ValueError otherwise)


class Lab:
    """Everything a request or the worker needs; created once per server process."""

    def __init__(self, settings: Settings) -> None:
        self.settings = settings
        upgrade(settings.database_url, artifacts_url=settings.series_url)
        self.engine: Engine = make_engine(settings.database_url, settings.busy_timeout_ms,
                                          settings.sqlite_max_pages)
        self.factory = make_sessionmaker(self.engine)
        self.series = SeriesStore(settings.series_url)
        artifacts.attach(self.factory, self.series)  # where sinks and readers find it
        interrupted = recover_interrupted(self.factory)
        if interrupted:
            log.warning("marked %d run(s) interrupted after an unclean stop", interrupted)
        self.bus = EventBus(self.factory)
        self.rig = make_rig(settings)
        self.run_bounds = RunBounds(settings.max_run_duration_s, settings.max_samples_per_run,
                                    settings.max_submission_run_s)
        self.worker = Worker(self.factory, self.rig, self.bus, settings.chunk_seconds,
                             settings.hic_max, self.run_bounds, settings.speed_margin)
        self.viewer: Viewer | None = None
        self.bootstrap_secret = ensure_bootstrap_token(self.factory, settings.bootstrap_token)
        self.limiter = FailureLimiter(settings.signin_failures_per_minute, 60.0)

    def start(self) -> None:
        if self.settings.viewer_enabled:
            from vsl_lab.viewer import start_viewer

            self.viewer = start_viewer(self)
            if self.viewer is not None:
                self.worker.observer = self.viewer.on_samples
        self.worker.start()

    def stop(self) -> None:
        self.worker.stop()
        if self.viewer is not None:
            self.viewer.stop()
        self.rig.close()
        self.engine.dispose()
