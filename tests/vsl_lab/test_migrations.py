"""The schema comes from the migrations, and it matches the models."""

import pytest
from alembic.autogenerate import compare_metadata
from alembic.migration import MigrationContext
from alembic.script import ScriptDirectory
from sqlalchemy import inspect, text

from vsl_lab.db.engine import make_engine
from vsl_lab.db.migrate import alembic_config, upgrade
from vsl_lab.db.models import Base


def test_models_and_migrations_agree(tmp_path):
    url = f"sqlite:///{tmp_path / 'm.sqlite3'}"
    upgrade(url)
    engine = make_engine(url)
    with engine.connect() as conn:
        diff = compare_metadata(MigrationContext.configure(conn), Base.metadata)
    assert diff == []
    tables = set(inspect(engine).get_table_names())
    assert tables >= {"queue_items", "runs", "api_tokens", "audit_log", "events",
                      "alembic_version"}
    assert "run_chunks" not in tables  # samples live in the artifact store (0003)


def test_sqlite_pragmas(tmp_path):
    url = f"sqlite:///{tmp_path / 'p.sqlite3'}"
    upgrade(url)
    with make_engine(url).connect() as conn:
        assert conn.execute(text("PRAGMA journal_mode")).scalar() == "wal"
        assert conn.execute(text("PRAGMA foreign_keys")).scalar() == 1
        assert conn.execute(text("PRAGMA busy_timeout")).scalar() == 10_000


def test_upgrade_is_idempotent(tmp_path):
    url = f"sqlite:///{tmp_path / 'i.sqlite3'}"
    upgrade(url)
    upgrade(url)
    with make_engine(url).connect() as conn:
        version = conn.execute(text("SELECT version_num FROM alembic_version")).scalar()
    head = ScriptDirectory.from_config(alembic_config(url)).get_current_head()
    assert version == head


@pytest.mark.both_databases
@pytest.mark.empty_database
def test_a_migration_longer_than_the_idle_timeout_keeps_its_lock(database_url, monkeypatch):
    """The connection holding PostgreSQL's migration lock waited idle in a transaction: a
    migration longer than the engine's 5 s idle_in_transaction_session_timeout (a loaded
    machine) lost the connection, the lock with it, and the unlock failed. A slow migration is
    injected: it is 6 s long before the real one runs."""
    import time

    from vsl_lab.db import migrate

    real = migrate.command.upgrade

    def slow(cfg, revision):  # type: ignore[no-untyped-def]
        time.sleep(6.0)  # the injected fault: a migration that takes this long
        real(cfg, revision)

    monkeypatch.setattr(migrate.command, "upgrade", slow)
    upgrade(database_url)  # raised OperationalError from the unlock when its session was ended
    engine = make_engine(database_url)
    with engine.connect() as conn:
        assert "runs" in inspect(conn).get_table_names()
    engine.dispose()
