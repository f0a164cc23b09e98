"""Engine and sessions: SQLite in WAL mode, foreign keys on, a busy timeout."""

from __future__ import annotations

from typing import Any

from sqlalchemy import Engine, create_engine, event
from sqlalchemy.orm import Session, sessionmaker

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
    return sessionmaker(bind=engine, expire_on_commit=False)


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
