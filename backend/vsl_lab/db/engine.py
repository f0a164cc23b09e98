"""Engine and sessions: SQLite in WAL mode, foreign keys on, a busy timeout, and write
transactions that take the write lock when they begin."""

from __future__ import annotations

from typing import Any

from sqlalchemy import Connection, Engine, create_engine, event, text
from sqlalchemy.orm import Session, SessionTransaction, SessionTransactionOrigin, sessionmaker

BUSY_TIMEOUT_MS = 10_000


def make_engine(url: str, busy_timeout_ms: int = BUSY_TIMEOUT_MS,
                max_pages: int | None = None) -> Engine:
    """An engine for ``url``; for SQLite it creates the file's folder and sets the pragmas.

    ``max_pages`` caps the file's size (SQLite then answers "database or disk is full").
    """
    kwargs: dict[str, Any] = {}
    if url.startswith("sqlite"):
        from pathlib import Path

        path = url.split("///", 1)[-1]
        if path and path != ":memory:":
            Path(path).parent.mkdir(parents=True, exist_ok=True)
        kwargs["connect_args"] = {"check_same_thread": False, "timeout": busy_timeout_ms / 1000}
    engine = create_engine(url, **kwargs)
    if url.startswith("sqlite"):
        @event.listens_for(engine, "connect")
        def _pragmas(dbapi_conn: Any, _record: Any) -> None:
            cur = dbapi_conn.cursor()
            cur.execute("PRAGMA journal_mode=WAL")
            cur.execute("PRAGMA foreign_keys=ON")
            cur.execute(f"PRAGMA busy_timeout={int(busy_timeout_ms)}")
            cur.execute("PRAGMA synchronous=NORMAL")
            if max_pages is not None:
                cur.execute(f"PRAGMA max_page_count={int(max_pages)}")
            cur.close()
    return engine


def make_sessionmaker(engine: Engine) -> sessionmaker[Session]:
    """Sessions; ``factory.begin()`` is a write transaction, ``factory()`` a read.

    On SQLite a write transaction starts with ``BEGIN IMMEDIATE``: it takes the database's
    write lock before its first read (waiting up to the busy timeout), so read-then-write
    changes such as "append after the last queue position" are serialised, and a stale read
    snapshot can never make a write fail. Reads (autobegun sessions) take no lock. Other
    dialects begin as usual; services that need the same guarantee there lock explicitly
    (see :func:`lock_table`).
    """
    factory = sessionmaker(bind=engine, expire_on_commit=False)
    event.listen(factory, "after_begin", _begin_immediate)
    return factory


def _begin_immediate(session: Session, transaction: SessionTransaction,
                     connection: Connection) -> None:
    if (connection.dialect.name == "sqlite" and transaction.parent is None
            and transaction.origin is SessionTransactionOrigin.BEGIN):
        # pysqlite has not begun yet (it would only before the first INSERT/UPDATE)
        connection.exec_driver_sql("BEGIN IMMEDIATE")


def lock_table(session: Session, table: str) -> None:
    """Serialise write transactions on ``table`` until commit: a no-op on SQLite, where a
    write transaction already holds the database's write lock; ``LOCK TABLE`` on PostgreSQL.
    """
    dialect = session.get_bind().dialect.name
    if dialect == "postgresql":
        session.execute(text(f'LOCK TABLE "{table}" IN SHARE ROW EXCLUSIVE MODE'))


def backup(url: str, destination: str) -> int:
    """Copy the SQLite database at ``url`` to ``destination`` with SQLite's online backup API
    (consistent while the server runs); returns the number of pages copied."""
    import sqlite3
    from pathlib import Path

    if not url.startswith("sqlite:///"):
        raise ValueError("backup needs an SQLite database URL (sqlite:///path)")
    source_path = url[len("sqlite:///"):]
    if not Path(source_path).exists():
        raise FileNotFoundError(f"no database at {source_path}")
    dest = Path(destination)
    if dest.exists():
        raise FileExistsError(f"{dest} exists; choose a new file")
    dest.parent.mkdir(parents=True, exist_ok=True)
    src = sqlite3.connect(source_path, timeout=BUSY_TIMEOUT_MS / 1000)
    dst = sqlite3.connect(str(dest))
    try:
        with dst:
            src.backup(dst, pages=1024)
        pages = int(dst.execute("PRAGMA page_count").fetchone()[0])
        if dst.execute("PRAGMA integrity_check").fetchone()[0] != "ok":
            raise RuntimeError("the backup failed its integrity check")
    finally:
        dst.close()
        src.close()
    return pages
