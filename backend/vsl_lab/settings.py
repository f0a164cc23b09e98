"""Settings of the lab server, read from environment variables prefixed ``VSL_LAB_``.

A leaf: it imports nothing of the lab, so every layer may read it (tests/test_architecture.py).
"""

from __future__ import annotations

import re
from functools import lru_cache
from pathlib import Path
from typing import Literal

from pydantic import Field, SecretStr, field_validator, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict


def parse_bridge_url(url: str) -> tuple[str, int]:
    """``bridge://host:port`` (``VSL_LAB_RIG``) as (host, port); ``ValueError`` otherwise."""
    if not url.startswith("bridge://"):
        raise ValueError(f"a bridge URL looks like bridge://host:port, got {url!r}")
    host, _, port = url[len("bridge://"):].rpartition(":")
    if not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"a bridge URL looks like bridge://host:port, got {url!r}")
    return host, int(port)


def default_url(database_url: str) -> str:
    """Where series go unless configured: ``<name>.series/`` beside an SQLite file (so that a
    backup copy ``lab.sqlite3`` has its ``lab.series/``), else ``./data/series``."""
    prefix = "sqlite:///"
    path = database_url[len(prefix):] if database_url.startswith(prefix) else ""
    if path and path != ":memory:" and not path.startswith("file:"):
        db = Path(path)
        return str(db.with_name(db.stem + ".series"))
    return str(Path("data") / "series")


class Settings(BaseSettings):
    """One place for every setting; e.g. ``VSL_LAB_PORT=8001 vsl-lab serve``."""

    model_config = SettingsConfigDict(env_prefix="VSL_LAB_", extra="ignore")

    database_url: str = "sqlite:///./data/vsl_lab.sqlite3"
    """SQLAlchemy URL of the run database (an SQLite file under ./data/ by default)."""
    host: str = "127.0.0.1"
    """Interface the API binds to; localhost unless configured."""
    port: int = Field(8000, ge=0, le=65535)
    viewer_enabled: bool = True
    """Start the viser 3D viewer in the server process."""
    viewer_host: str = "127.0.0.1"
    viewer_port: int = Field(8080, ge=0, le=65535)
    viewer_ticket_ttl_s: float = Field(60.0, gt=0, le=3600, allow_inf_nan=False)
    """How long a 3D-viewer ticket (``POST /api/v1/viewer/ticket``) stays valid [s]; single use."""
    rig: str = "sim"
    """``sim`` for the simulated rig, ``bridge://host:port`` for a rig over the network."""
    rig_secret: SecretStr | None = None
    """The shared secret that authenticates the rig link (``bridge://``; ≥ 16 bytes). Prefer
    ``rig_secret_file``; never put it on a command line."""
    rig_secret_file: Path | None = None
    """A file holding the rig link's shared secret (trailing newline ignored)."""
    rig_progress_timeout_s: float = Field(5.0, gt=0, le=600, allow_inf_nan=False)
    """A bridged run that receives no samples for this long fails and the link is re-made [s]."""
    rig_stop_timeout_s: float = Field(10.0, gt=0, le=600, allow_inf_nan=False)
    """A bridged run whose stop the rig does not confirm (``finished``) in this long fails [s]."""
    hic_max: float = Field(0.01, gt=0, allow_inf_nan=False)
    """HIC_max for the safety interlock (eq. 62). 0.01 admits the paper's VC = 1 rad/s motion
    test against the rigid dummy-head model with 4 % margin."""
    speed_margin: float = Field(0.05, gt=0, le=0.5, allow_inf_nan=False)
    """The rig-side speed supervisor stops a run whose measured hub or tip speed exceeds the
    HIC-derived limit by this fraction [-] (a jerk-limited stop, then torque off)."""
    max_run_duration_s: float = Field(120.0, gt=0, le=3600, allow_inf_nan=False)
    """Longest motion run accepted (planned move plus settle) [s]."""
    max_samples_per_run: int = Field(1_000_000, ge=1000)
    """Most samples a motion run may record."""
    max_submission_run_s: float = Field(7200.0, gt=0, allow_inf_nan=False)
    """Most motion run time one submission (an item or a batch) may ask for [s]; the
    interlock simulates each spec, so this bounds the work of one request."""
    estop_timeout_s: float = Field(0.5, gt=0, le=10, allow_inf_nan=False)
    """How long an e-stop waits for the rig's confirmation before it reports 503 [s]; an API
    process without a worker waits this + 0.25 s for the workers' answers in the database."""
    worker_lease_s: float = Field(10.0, ge=1, le=600, allow_inf_nan=False)
    """A worker's lease [s], renewed every second (or lease/5): a worker silent for this long
    is dead, and its running item is recovered as ``interrupted`` by any other process (at
    once when its process is gone from the same host)."""
    bootstrap_token: str | None = None
    """If set and the database has no tokens, this becomes the first admin token (for CI and
    scripted deployments); otherwise one is generated and printed once."""
    admin_token_file: Path | None = None
    """Where the generated first admin token is written (owner-only, mode 0600). Default:
    ``<name>.admin-token`` beside the SQLite file (``./data/vsl_lab.admin-token``), or
    ``./data/admin-token`` for other databases."""
    cors_origins: list[str] = []
    """Allowed CORS origins; none by default (closed)."""
    max_request_bytes: int = Field(1_000_000, ge=1024)
    """Largest request body accepted [bytes]."""
    max_batch: int = Field(1000, ge=1)
    """Most experiments in one batch submission."""
    batch_check_inline_max: int = Field(50, ge=1)
    """A batch of more items than this is accepted at once (202) as a pending batch, checked
    in the background (``GET /api/v1/queue/batches/{id}``); smaller ones are checked inside
    their request (201 with the queued items)."""
    interlock_workers: int = Field(0, ge=0, le=256)
    """Processes the interlock's predictions of a batch run on (0: one per core; 1: in the
    request's or the batch's own thread)."""
    chunk_seconds: float = Field(0.25, gt=0, le=10)
    """Simulated seconds per stored time-series chunk."""
    artifacts_url: str | None = None
    """Where run series go as Parquet: a directory or any fsspec URL (``s3://bucket/lab``,
    ``file:///srv/lab/series``). Default: ``<name>.series/`` beside the SQLite database
    file, or ``./data/series`` for other databases. ``s3://`` needs ``pip install
    'vsl-lab[s3]'`` (s3fs) and takes its endpoint and credentials where botocore looks:
    ``AWS_ENDPOINT_URL_S3`` (MinIO, Ceph and other S3-compatible servers),
    ``AWS_ACCESS_KEY_ID``/``AWS_SECRET_ACCESS_KEY``/``AWS_DEFAULT_REGION`` or a profile; or
    fsspec's ``FSSPEC_S3='{"endpoint_url": "…"}'``. Every process that records or reads
    series (API, workers, Dask workers) needs the same."""
    compute: str | None = None
    """Where simulated items of a batch run: unset for the worker itself, one at a time;
    ``dask://host:port`` for a Dask scheduler; ``local-dask`` for a local Dask cluster that
    the server starts on 127.0.0.1 (``compute_workers`` processes)."""
    compute_workers: int = Field(2, ge=1, le=256)
    """Worker processes of a ``local-dask`` cluster (one thread each)."""
    log_level: Literal["debug", "info", "warning", "error"] = "info"
    signin_failures_per_minute: int = Field(20, ge=1)
    """Failed sign-ins from one address per minute before it gets 429s."""
    busy_timeout_ms: int = Field(10_000, ge=0)
    """How long a write waits for a locked SQLite database before it fails [ms]."""
    sqlite_max_pages: int | None = Field(None, ge=1)
    """Cap on the database size in pages (tests use it to simulate a full disk)."""
    forwarded_allow_ips: str = ""
    """Comma-separated addresses or networks of reverse proxies whose ``X-Forwarded-For`` is
    trusted (e.g. ``127.0.0.1`` behind nginx on this host). Empty, the default: no forwarded
    header is trusted, and the sign-in limiter counts the TCP peer's address."""
    series_max_values_json: int = Field(1_000_000, ge=1000)
    """Most values, samples × (channels + 1), in one JSON ``/series`` answer (≈ 20 bytes
    each); larger requests get a 422 that says to decimate, narrow the range or use npz."""
    series_max_values_binary: int = Field(5_000_000, ge=1000)
    """Most values in one csv or npz ``/series`` answer."""
    max_event_streams: int = Field(100, ge=1)
    """Most ``/events`` streams open at once; one more gets a 503 with ``Retry-After``."""
    event_streams_per_token: int = Field(10, ge=1)
    """Most ``/events`` streams one token may hold open; one more gets a 429 with
    ``Retry-After`` (a browser tab needs one)."""
    event_streams_reserved: int = Field(20, ge=0)
    """Of ``max_event_streams``, the slots only operator and admin tokens' streams may take:
    viewers' streams together never hold more than the rest, so they cannot keep an
    operator's stream out. Less than ``max_event_streams``."""
    expensive_requests_per_token: int = Field(4, ge=1)
    """Most expensive requests (a calibration's fit, compare, series, the run and calibration
    lists, a sweep's expansion) one token may have in progress at once; one more gets a 429
    with ``Retry-After``, so that no token can fill the server's threads and CPU."""
    event_stream_max_s: float = Field(300.0, gt=0, le=86400)
    """Longest life of one ``/events`` stream [s]; then it ends and the client resumes with
    ``Last-Event-ID`` (browsers' EventSource does so by itself)."""

    @model_validator(mode="after")
    def _reserved_streams(self) -> Settings:
        if self.event_streams_reserved >= self.max_event_streams:
            raise ValueError(
                f"event_streams_reserved ({self.event_streams_reserved}) must be less than "
                f"max_event_streams ({self.max_event_streams}), or viewers could open no "
                "stream: lower VSL_LAB_EVENT_STREAMS_RESERVED or raise "
                "VSL_LAB_MAX_EVENT_STREAMS")
        return self

    @field_validator("rig")
    @classmethod
    def _rig(cls, value: str) -> str:
        if value != "sim":
            parse_bridge_url(value)
        return value

    @field_validator("compute")
    @classmethod
    def _compute(cls, value: str | None) -> str | None:
        if value in (None, "", "local-dask"):
            return value or None
        if not re.fullmatch(r"dask://[A-Za-z0-9_.\-\[\]:]+:\d{1,5}", value):
            raise ValueError(f"compute must be local-dask or dask://host:port, got {value!r}")
        return value

    @property
    def series_url(self) -> str:
        """The artifact store's URL (``artifacts_url`` or its default)."""
        return self.artifacts_url or default_url(self.database_url)

    @property
    def admin_token_path(self) -> Path:
        """The file of the first admin token (``admin_token_file`` or its default)."""
        if self.admin_token_file is not None:
            return self.admin_token_file
        db = self.sqlite_path
        if db is not None and str(db) != ":memory:" and not str(db).startswith("file:"):
            return db.with_name(db.stem + ".admin-token")
        return Path("data") / "admin-token"

    @property
    def sqlite_path(self) -> Path | None:
        """The database file, for SQLite URLs."""
        prefix = "sqlite:///"
        if self.database_url.startswith(prefix):
            return Path(self.database_url[len(prefix):])
        return None


@lru_cache
def get_settings() -> Settings:
    return Settings()
