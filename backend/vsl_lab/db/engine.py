"""Engine and sessions: SQLite in WAL mode, foreign keys on, a busy timeout, and write
transactions that take the write lock when they begin; or PostgreSQL through psycopg 3.
Online backup and restore for both."""

from __future__ import annotations

import os
import uuid
from typing import Any

from sqlalchemy import Connection, Engine, create_engine, event, text
from sqlalchemy.orm import Session, SessionTransaction, SessionTransactionOrigin, sessionmaker

BUSY_TIMEOUT_MS = 10_000


def normalize_url(url: str) -> str:
    """``postgresql://`` and ``postgres://`` URLs use psycopg 3 (the driver VSL Lab ships)."""
    for prefix in ("postgresql://", "postgres://"):
        if url.startswith(prefix):
            return "postgresql+psycopg://" + url[len(prefix):]
    return url


def is_postgres(url: str) -> bool:
    return normalize_url(url).startswith("postgresql")


PG_POOL_SIZE, PG_MAX_OVERFLOW = 10, 30
"""Connections one process holds to PostgreSQL at most: its pool plus the overflow (checked
against the server's ``max_connections`` by ``services.fleet.connection_budget``)."""
PG_APPLICATION = "vsl-lab"
"""``application_name`` of the connections, followed by ``/<pid>/<engine>``: one per pool."""


def make_engine(url: str, busy_timeout_ms: int = BUSY_TIMEOUT_MS,
                max_pages: int | None = None) -> Engine:
    """An engine for ``url``; for SQLite it creates the file's folder and sets the pragmas.

    ``max_pages`` caps the file's size (SQLite then answers "database or disk is full").
    """
    url = normalize_url(url)
    kwargs: dict[str, Any] = {}
    if is_postgres(url):
        # the API's thread pool and the worker's threads share one pool per process
        kwargs.update(pool_size=PG_POOL_SIZE, max_overflow=PG_MAX_OVERFLOW, pool_pre_ping=True)
        # a process that hangs (SIGSTOP, a debugger) inside a transaction would hold its locks
        # on the queue forever and stall every other process: the server ends such a session
        # after 5 s idle in its transaction (ours last milliseconds), which frees the locks
        kwargs["connect_args"] = {"options": "-c idle_in_transaction_session_timeout=5000",
                                  "application_name": f"{PG_APPLICATION}/{os.getpid()}/"
                                                      f"{uuid.uuid4().hex[:8]}"}
    if url.startswith("sqlite"):
        from pathlib import Path

        path = url.split("///", 1)[-1]
        if path and path != ":memory:":
            Path(path).parent.mkdir(parents=True, exist_ok=True)
        kwargs["connect_args"] = {"check_same_thread": False, "timeout": busy_timeout_ms / 1000}
        # as many connections as the API's thread pool (40) plus the worker, the event streams
        # and the lease and command threads can hold at once: a request must wait for the
        # database's lock, never for a pooled connection (50 clients exhausted the default 15
        # and got 500s after 30 s). WAL readers do not block each other; connections are cheap.
        kwargs.update(pool_size=10, max_overflow=70)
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
    """Copy the database at ``url`` to the new file ``destination`` while the server runs.

    SQLite: SQLite's online backup API, then an integrity check; returns the pages copied.
    PostgreSQL: ``pg_dump --format=custom`` (one consistent snapshot); returns the bytes
    written. Restore with :func:`restore` (``vsl-lab db restore``).
    """
    import sqlite3
    from pathlib import Path

    if is_postgres(url):
        return _pg_dump(url, destination)
    if not url.startswith("sqlite:///"):
        raise ValueError("backup needs an SQLite (sqlite:///path) or PostgreSQL URL")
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


def restore(url: str, source: str) -> None:
    """Replace the database at ``url`` with the backup ``source`` (stop every server and worker
    process first).

    SQLite: the copy is checked, then written over the file (and its WAL) at ``url``.
    PostgreSQL: ``pg_restore --clean --if-exists --single-transaction`` into the database at
    ``url``, which must exist (e.g. ``createdb``); its objects are replaced.
    """
    import shutil
    import sqlite3
    from pathlib import Path

    src = Path(source)
    if not src.exists():
        raise FileNotFoundError(f"no backup at {src}")
    if is_postgres(url):
        _pg_run("pg_restore", "--clean", "--if-exists", "--no-owner", "--single-transaction",
                "--exit-on-error", "--dbname", libpq_url(url), str(src))
        return
    if not url.startswith("sqlite:///"):
        raise ValueError("restore needs an SQLite (sqlite:///path) or PostgreSQL URL")
    con = sqlite3.connect(str(src))
    try:
        if con.execute("PRAGMA integrity_check").fetchone()[0] != "ok":
            raise RuntimeError(f"{src} failed its integrity check; not restored")
    finally:
        con.close()
    target = Path(url[len("sqlite:///"):])
    target.parent.mkdir(parents=True, exist_ok=True)
    for suffix in ("-wal", "-shm"):
        Path(f"{target}{suffix}").unlink(missing_ok=True)
    tmp = target.with_name(target.name + ".restoring")
    shutil.copyfile(src, tmp)
    tmp.replace(target)


def libpq_url(url: str) -> str:
    """The URL as PostgreSQL's own tools take it (no SQLAlchemy driver name)."""
    url = normalize_url(url)
    return "postgresql://" + url.split("://", 1)[1]


def pg_tool(name: str) -> str:
    """``pg_dump``/``pg_restore``: ``$VSL_LAB_PG_BIN``, ``PATH``, or Debian's
    ``/usr/lib/postgresql/<newest>/bin``."""
    import glob
    import os
    import shutil

    env = os.environ.get("VSL_LAB_PG_BIN")
    candidates = [os.path.join(env, name)] if env else []
    found = shutil.which(name)
    if found:
        candidates.append(found)
    candidates += sorted(glob.glob(f"/usr/lib/postgresql/*/bin/{name}"), reverse=True)
    for c in candidates:
        if os.access(c, os.X_OK):
            return c
    raise FileNotFoundError(f"{name} not found: install PostgreSQL's client tools "
                            "(Debian: postgresql-client) or set VSL_LAB_PG_BIN")


def _pg_run(tool: str, *args: str) -> None:
    import subprocess

    out = subprocess.run([pg_tool(tool), *args], capture_output=True, text=True, check=False)
    if out.returncode != 0:
        raise RuntimeError(f"{tool} failed (exit {out.returncode}): {out.stderr.strip()}")


def _pg_dump(url: str, destination: str) -> int:
    from pathlib import Path

    dest = Path(destination)
    if dest.exists():
        raise FileExistsError(f"{dest} exists; choose a new file")
    dest.parent.mkdir(parents=True, exist_ok=True)
    tmp = dest.with_name(dest.name + ".partial")
    try:
        _pg_run("pg_dump", "--format=custom", "--no-owner", "--file", str(tmp), libpq_url(url))
        tmp.replace(dest)
    finally:
        tmp.unlink(missing_ok=True)
    return dest.stat().st_size
