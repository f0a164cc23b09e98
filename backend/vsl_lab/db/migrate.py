"""Apply the Alembic migrations programmatically (what the server does on start)."""

from __future__ import annotations

import os
from pathlib import Path

from alembic import command
from alembic.config import Config


def alembic_dir() -> Path:
    """The repository's ``alembic/`` folder (or ``$VSL_LAB_ALEMBIC_DIR``)."""
    env = os.environ.get("VSL_LAB_ALEMBIC_DIR")
    if env:
        return Path(env)
    for parent in Path(__file__).resolve().parents:
        candidate = parent / "alembic" / "env.py"
        if candidate.exists():
            return candidate.parent
    raise RuntimeError("cannot find the alembic/ folder; set VSL_LAB_ALEMBIC_DIR")


def alembic_config(url: str, artifacts_url: str | None = None) -> Config:
    """``artifacts_url``: the series store that migrations which move samples use (else the
    settings' ``VSL_LAB_ARTIFACTS_URL`` or its default beside the database)."""
    cfg = Config()
    cfg.set_main_option("script_location", str(alembic_dir()))
    cfg.set_main_option("sqlalchemy.url", url)
    cfg.attributes["url"] = url
    if artifacts_url is not None:
        cfg.attributes["artifacts_url"] = artifacts_url
    return cfg


MIGRATION_LOCK = 0x76736C6C6162
"""PostgreSQL advisory lock key ("vsllab") held while migrating."""


def upgrade(url: str, revision: str = "head", artifacts_url: str | None = None) -> None:
    """Bring the database at ``url`` to ``revision`` (creating the file if needed).

    Several processes may start at once: they migrate one after the other (an advisory lock
    on PostgreSQL, a lock file beside an SQLite database), and the later ones find nothing
    to do.
    """
    from sqlalchemy import text

    from vsl_lab.db.engine import is_postgres, make_engine, normalize_url

    url = normalize_url(url)
    cfg = alembic_config(url, artifacts_url)
    engine = make_engine(url)  # creates the folder of an SQLite file
    try:
        if is_postgres(url):
            # autocommit: the lock is the session's, and the connection that holds it waits
            # outside any transaction (idle in one, the server would end it after the
            # engine's idle_in_transaction_session_timeout — a migration on a loaded machine
            # took longer — and with it the lock, while the migration went on)
            with engine.connect().execution_options(isolation_level="AUTOCOMMIT") as conn:
                conn.execute(text("SELECT pg_advisory_lock(:k)"), {"k": MIGRATION_LOCK})
                try:
                    command.upgrade(cfg, revision)
                finally:
                    conn.execute(text("SELECT pg_advisory_unlock(:k)"), {"k": MIGRATION_LOCK})
            return
        path = url.split("///", 1)[-1] if url.startswith("sqlite") else ""
        if not path or path == ":memory:" or path.startswith("file:"):
            command.upgrade(cfg, revision)
            return
        import fcntl

        with open(f"{path}.migrate-lock", "a") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            try:
                command.upgrade(cfg, revision)
            finally:
                fcntl.flock(lock, fcntl.LOCK_UN)
    finally:
        engine.dispose()
