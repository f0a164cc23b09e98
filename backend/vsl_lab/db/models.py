"""ORM models. The schema changes only through the migrations in ``alembic/``."""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Any

from sqlalchemy import (
    JSON,
    DateTime,
    Float,
    ForeignKey,
    Index,
    Integer,
    String,
    Text,
)
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column
from sqlalchemy.types import TypeDecorator


def utcnow() -> datetime:
    return datetime.now(UTC)


class UTCDateTime(TypeDecorator[datetime]):
    """A UTC instant, returned as an aware UTC datetime.

    SQLite has no time zones: there the value is stored as naive UTC. PostgreSQL's columns are
    ``timestamptz``, and the value is bound with its zone, so the database's ``TimeZone``
    setting never shifts it. A naive value given to a query means UTC.
    """

    impl = DateTime(timezone=True)
    cache_ok = True

    def process_bind_param(self, value: datetime | None, dialect: Any) -> datetime | None:
        if value is None:
            return None
        value = (value.replace(tzinfo=UTC) if value.tzinfo is None
                 else value.astimezone(UTC))
        if dialect.name == "sqlite":
            return value.replace(tzinfo=None)
        return value

    def process_result_value(self, value: datetime | None, dialect: Any) -> datetime | None:
        if value is None:
            return None
        if value.tzinfo is None:
            return value.replace(tzinfo=UTC)
        return value.astimezone(UTC)


class Base(DeclarativeBase):
    pass


class QueueItem(Base):
    """One submitted experiment, from the queue to its exit status."""

    __tablename__ = "queue_items"
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    position: Mapped[int | None] = mapped_column(Integer, index=True)
    """Place in the queue (1 = next) while queued; None once started or ended."""
    state: Mapped[str] = mapped_column(String(16), index=True)
    kind: Mapped[str] = mapped_column(String(16))
    spec: Mapped[dict[str, Any]] = mapped_column(JSON)
    batch_id: Mapped[str | None] = mapped_column(String(36), index=True)
    submitted_by: Mapped[str] = mapped_column(String(64))
    created_at: Mapped[datetime] = mapped_column(UTCDateTime(), default=utcnow)
    started_at: Mapped[datetime | None] = mapped_column(UTCDateTime())
    finished_at: Mapped[datetime | None] = mapped_column(UTCDateTime())
    progress: Mapped[float] = mapped_column(Float, default=0.0)
    error: Mapped[str | None] = mapped_column(Text)
    run_id: Mapped[int | None] = mapped_column(ForeignKey("runs.id", ondelete="SET NULL"))
    worker_id: Mapped[str | None] = mapped_column(String(32), index=True)
    """The worker that claimed the item (see :class:`WorkerLease`)."""
    campaign_id: Mapped[int | None] = mapped_column(Integer, index=True)
    """The campaign that proposed it (see :class:`CampaignTrial`); None: submitted by hand."""


class Run(Base):
    """A run on the rig: its spec, status, and summary metrics as real columns. Its samples
    are in the artifact store (``services.artifacts``), ``n_samples`` of them."""

    __tablename__ = "runs"
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    status: Mapped[str] = mapped_column(String(16), index=True)
    kind: Mapped[str] = mapped_column(String(16), index=True)
    spec: Mapped[dict[str, Any]] = mapped_column(JSON)
    rig_mode: Mapped[str] = mapped_column(String(64))
    software_version: Mapped[str] = mapped_column(String(32))
    created_at: Mapped[datetime] = mapped_column(UTCDateTime(), default=utcnow,
                                                 index=True)
    started_at: Mapped[datetime | None] = mapped_column(UTCDateTime())
    finished_at: Mapped[datetime | None] = mapped_column(UTCDateTime())
    error: Mapped[str | None] = mapped_column(Text)
    channels: Mapped[list[str]] = mapped_column(JSON)
    sample_rate_hz: Mapped[float] = mapped_column(Float)
    n_samples: Mapped[int] = mapped_column(Integer, default=0)
    gaps: Mapped[list[Any]] = mapped_column(JSON, default=list)
    tags: Mapped[list[str]] = mapped_column(JSON, default=list)
    note: Mapped[str | None] = mapped_column(Text)
    # spec summary
    controller: Mapped[str | None] = mapped_column(String(16), index=True)
    stiffness_mode: Mapped[str | None] = mapped_column(String(16))
    link_mode: Mapped[str | None] = mapped_column(String(8), index=True)
    covering: Mapped[str | None] = mapped_column(String(8), index=True)
    target_angle_rad: Mapped[float | None] = mapped_column(Float)
    v_max_rad_s: Mapped[float | None] = mapped_column(Float)
    a_max_rad_s2: Mapped[float | None] = mapped_column(Float)
    j_max_rad_s3: Mapped[float | None] = mapped_column(Float)
    impact_speed_m_s: Mapped[float | None] = mapped_column(Float, index=True)
    seed: Mapped[int | None] = mapped_column(Integer)
    # metrics
    duration_s: Mapped[float | None] = mapped_column(Float)
    hic15: Mapped[float | None] = mapped_column(Float, index=True)
    hic15_first_phase: Mapped[float | None] = mapped_column(Float)
    peak_force_n: Mapped[float | None] = mapped_column(Float, index=True)
    peak_head_accel_g: Mapped[float | None] = mapped_column(Float)
    tip_deflection_rms_mm: Mapped[float | None] = mapped_column(Float, index=True)
    tracking_error_rms_rad: Mapped[float | None] = mapped_column(Float)
    tracking_error_max_rad: Mapped[float | None] = mapped_column(Float)
    peak_speed_rad_s: Mapped[float | None] = mapped_column(Float)
    peak_torque_nm: Mapped[float | None] = mapped_column(Float)
    metrics_extra: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)
    """Metrics that are not columns (contact phases, torque cut time, final error, ...)."""
    calibration_id: Mapped[int | None] = mapped_column(Integer, index=True)
    """The calibration active when the run was claimed: the model its interlock predicted with
    (and, on the simulated rig, the plant it ran on); None: the nominal model."""
    campaign_id: Mapped[int | None] = mapped_column(Integer, index=True)
    """The campaign whose trial it is (its queue item's); None: not a campaign's."""

    __table_args__ = (Index("ix_runs_kind_covering_hic15", "kind", "covering", "hic15"),
                      Index("ix_runs_kind_controller_psi", "kind", "controller",
                            "tip_deflection_rms_mm"))


RUN_JSON_COLUMNS = frozenset(c.name for c in Run.__table__.c if isinstance(c.type, JSON))
"""The columns of a run stored as JSON (spec, channels, gaps, tags, metrics_extra)."""


class ApiToken(Base):
    """A bearer token, stored as its SHA-256 hash."""

    __tablename__ = "api_tokens"
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(String(64))
    role: Mapped[str] = mapped_column(String(16))
    token_hash: Mapped[str] = mapped_column(String(64), unique=True)
    prefix: Mapped[str] = mapped_column(String(12))
    created_at: Mapped[datetime] = mapped_column(UTCDateTime(), default=utcnow)
    revoked_at: Mapped[datetime | None] = mapped_column(UTCDateTime())


class AuditEvent(Base):
    """Who did what: submissions, cancellations, stops, token changes."""

    __tablename__ = "audit_log"
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    at: Mapped[datetime] = mapped_column(UTCDateTime(), default=utcnow)
    actor: Mapped[str] = mapped_column(String(64))
    action: Mapped[str] = mapped_column(String(32), index=True)
    target: Mapped[str | None] = mapped_column(String(64))
    detail: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)


class Event(Base):
    """The events stream (SSE), persisted so that clients can resume with Last-Event-ID."""

    __tablename__ = "events"
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    at: Mapped[datetime] = mapped_column(UTCDateTime(), default=utcnow)
    type: Mapped[str] = mapped_column(String(32))
    data: Mapped[dict[str, Any]] = mapped_column(JSON)


class KeyValue(Base):
    """Small persistent server state (e.g. whether the queue is paused)."""

    __tablename__ = "key_values"
    key: Mapped[str] = mapped_column(String(64), primary_key=True)
    value: Mapped[Any] = mapped_column(JSON)


class WorkerLease(Base):
    """A worker process and its lease: it heartbeats every second or so; once its lease has
    expired (or, on its own host, its process is gone) its running item is ``interrupted``."""

    __tablename__ = "workers"
    id: Mapped[str] = mapped_column(String(32), primary_key=True)
    host: Mapped[str] = mapped_column(String(255))
    pid: Mapped[int] = mapped_column(Integer)
    rig: Mapped[str] = mapped_column(String(255))
    """The rig setting (``sim`` or the bridge URL)."""
    rig_mode: Mapped[str] = mapped_column(String(64))
    started_at: Mapped[datetime] = mapped_column(UTCDateTime(), default=utcnow)
    heartbeat_at: Mapped[datetime] = mapped_column(UTCDateTime(), default=utcnow)
    lease_expires_at: Mapped[datetime] = mapped_column(UTCDateTime(), index=True)
    stopped_at: Mapped[datetime | None] = mapped_column(UTCDateTime())
    status: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)
    """The rig's last status and limits, the hold and the running item, as of the heartbeat."""


class RigLease(Base):
    """Who drives a bridged rig: exactly one worker, while its lease lasts."""

    __tablename__ = "rig_leases"
    rig: Mapped[str] = mapped_column(String(255), primary_key=True)
    worker_id: Mapped[str] = mapped_column(String(32))
    expires_at: Mapped[datetime] = mapped_column(UTCDateTime())


class Command(Base):
    """An order to one worker (abort, estop, reset, resume) from any API process, and the
    worker's answer (``result``, e.g. whether the rig confirmed the stop)."""

    __tablename__ = "commands"
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    at: Mapped[datetime] = mapped_column(UTCDateTime(), default=utcnow)
    action: Mapped[str] = mapped_column(String(16))
    worker_id: Mapped[str] = mapped_column(String(32))
    item_id: Mapped[int | None] = mapped_column(Integer)
    actor: Mapped[str] = mapped_column(String(64))
    reason: Mapped[str | None] = mapped_column(Text)
    state: Mapped[str] = mapped_column(String(16), default="pending")
    """``pending`` until the worker acted, then ``done``."""
    done_at: Mapped[datetime | None] = mapped_column(UTCDateTime())
    result: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)

    __table_args__ = (Index("ix_commands_worker_state", "worker_id", "state"),)


CALIBRATION_STATES = ("queued", "running", "completed", "failed", "cancelled", "interrupted")


class Calibration(Base):
    """An identification of the rig's parameters from stored runs (``vsl.identify``), and
    whether it is the rig's active model."""

    __tablename__ = "calibrations"
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    created_at: Mapped[datetime] = mapped_column(UTCDateTime(), default=utcnow)
    created_by: Mapped[str] = mapped_column(String(64))
    status: Mapped[str] = mapped_column(String(16), index=True)
    item_id: Mapped[int | None] = mapped_column(Integer)
    """The queue item that runs it in a worker."""
    filter: Mapped[str | None] = mapped_column(Text)
    """The run filter it was asked for (None: explicit run ids)."""
    run_ids: Mapped[list[int]] = mapped_column(JSON)
    holdout_run_ids: Mapped[list[int] | None] = mapped_column(JSON, default=list)
    """Which of ``run_ids`` the fit did not see: the model is scored on them (None: none)."""
    fit: Mapped[list[str]] = mapped_column(JSON)
    note: Mapped[str | None] = mapped_column(Text)
    finished_at: Mapped[datetime | None] = mapped_column(UTCDateTime())
    error: Mapped[str | None] = mapped_column(Text)
    result: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)
    """Estimates, standard errors, what was not identifiable, residuals per channel, ..."""
    model: Mapped[dict[str, Any] | None] = mapped_column(JSON)
    """The identified rig model (``vsl.twin.RigModel.to_dict()``)."""
    active: Mapped[bool] = mapped_column(default=False, index=True)
    activated_at: Mapped[datetime | None] = mapped_column(UTCDateTime())
    activated_by: Mapped[str | None] = mapped_column(String(64))


PENDING_BATCH_STATES = ("checking", "queued", "refused", "failed")


class PendingBatch(Base):
    """A batch too large to check inside its request: accepted at once, its items checked in
    the background (``services.pending_batches``), then all queued in one transaction — or
    none, and the refused items listed."""

    __tablename__ = "pending_batches"
    id: Mapped[str] = mapped_column(String(36), primary_key=True)
    """Also the ``batch_id`` of its queue items once queued."""
    state: Mapped[str] = mapped_column(String(16), index=True)
    total: Mapped[int] = mapped_column(Integer)
    checked: Mapped[int] = mapped_column(Integer, default=0)
    """Items whose verdict is known so far."""
    refused: Mapped[list[dict[str, Any]]] = mapped_column(JSON, default=list)
    """Each refused item: ``{"index", "path", "message"}`` (path ``items.<i>.<field>``)."""
    error: Mapped[str | None] = mapped_column(Text)
    """Why the checks did not finish (state ``failed``)."""
    item_ids: Mapped[list[int]] = mapped_column(JSON, default=list)
    submitted_by: Mapped[str] = mapped_column(String(64))
    checker: Mapped[str] = mapped_column(String(96))
    """``host:pid`` of the process that checks it (a batch whose checker died is failed)."""
    created_at: Mapped[datetime] = mapped_column(UTCDateTime(), default=utcnow)
    finished_at: Mapped[datetime | None] = mapped_column(UTCDateTime())


CAMPAIGN_STATES = ("running", "paused", "completed", "cancelled")
TRIAL_STATES = ("running", "complete", "infeasible", "failed", "cancelled")


class Campaign(Base):
    """An optimisation over a spec's fields (``services.campaigns``): its spec, its state, and
    which API process drives it while its lease lasts."""

    __tablename__ = "campaigns"
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(String(128))
    state: Mapped[str] = mapped_column(String(16), index=True)
    spec: Mapped[dict[str, Any]] = mapped_column(JSON)
    """The :class:`~vsl_lab.services.campaigns.spec.CampaignSpec` it was created with."""
    created_by: Mapped[str] = mapped_column(String(64))
    created_at: Mapped[datetime] = mapped_column(UTCDateTime(), default=utcnow)
    finished_at: Mapped[datetime | None] = mapped_column(UTCDateTime())
    driver: Mapped[str | None] = mapped_column(String(96))
    """``host:pid`` of the process that drives it, until ``driver_until``."""
    driver_until: Mapped[datetime | None] = mapped_column(UTCDateTime())


class CampaignTrial(Base):
    """One proposal of a campaign: its parameters, the queue items that run it (written in the
    transaction that queues them) and, once they ended, its objective and constraint values."""

    __tablename__ = "campaign_trials"
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    campaign_id: Mapped[int] = mapped_column(ForeignKey("campaigns.id", ondelete="CASCADE"))
    number: Mapped[int] = mapped_column(Integer)
    """0, 1, …: the optimiser's trial number (unique per campaign)."""
    state: Mapped[str] = mapped_column(String(16), index=True)
    params: Mapped[dict[str, Any]] = mapped_column(JSON)
    item_ids: Mapped[list[int]] = mapped_column(JSON, default=list)
    """The trial's queue items: its run, then its paired impact (if any); [] if refused."""
    run_ids: Mapped[list[int]] = mapped_column(JSON, default=list)
    values: Mapped[list[float] | None] = mapped_column(JSON)
    """The objectives' values, in the campaign's order."""
    constraints: Mapped[list[float] | None] = mapped_column(JSON)
    """Each constraint's violation (≤ 0: met), in the campaign's order."""
    refused_field: Mapped[str | None] = mapped_column(String(128))
    refused_message: Mapped[str | None] = mapped_column(Text)
    error: Mapped[str | None] = mapped_column(Text)
    retry_of: Mapped[int | None] = mapped_column(Integer)
    """The number of the failed trial this one retries with the same parameters."""
    created_at: Mapped[datetime] = mapped_column(UTCDateTime(), default=utcnow)
    finished_at: Mapped[datetime | None] = mapped_column(UTCDateTime())

    __table_args__ = (Index("ux_campaign_trials_number", "campaign_id", "number",
                            unique=True),)
