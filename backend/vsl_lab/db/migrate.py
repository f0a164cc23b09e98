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


def upgrade(url: str, revision: str = "head", artifacts_url: str | None = None) -> None:
    """Bring the database at ``url`` to ``revision`` (creating the file if needed)."""
    from vsl_lab.db.engine import make_engine

    make_engine(url).dispose()  # creates the folder of an SQLite file
    command.upgrade(alembic_config(url, artifacts_url), revision)
