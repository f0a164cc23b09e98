"""Real ``vsl-lab api`` and ``vsl-lab worker`` processes on one database, for the red team's
tests of issue 12 (many processes)."""

from __future__ import annotations

import os
import signal
import sqlite3
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

from sqlalchemy.orm import Session, sessionmaker

from tests.vsl_lab.conftest import ServerProcess
from vsl_lab.db.engine import make_engine, make_sessionmaker
from vsl_lab.db.models import QueueItem, WorkerLease

API = "/api/v1"
LONG_MOTION = {"kind": "motion", "realtime": True, "settle_s": 20.0}
"""About 26 s in real time: outlives every test here."""


@dataclass
class Fleet:
    database_url: str
    apis: list[ServerProcess]
    workers: list[ServerProcess]
    _factory: sessionmaker[Session] | None = field(default=None, repr=False)

    def db(self) -> sessionmaker[Session]:
        if self._factory is None:
            self._factory = make_sessionmaker(make_engine(self.database_url))
        return self._factory

    def worker_of(self, item_id: int) -> ServerProcess:
        with self.db()() as s:
            item = s.get(QueueItem, item_id)
            assert item is not None and item.worker_id is not None
            lease = s.get(WorkerLease, item.worker_id)
            assert lease is not None
        return next(w for w in self.workers if w.pid == lease.pid)

    def worker_id_of(self, proc: ServerProcess) -> str:
        with self.db()() as s:
            rows = [w for w in s.query(WorkerLease).all() if w.pid == proc.pid]
        assert rows, "no lease row for that process"
        return rows[-1].id


def start_all(procs: list[ServerProcess]) -> None:
    threads = [threading.Thread(target=p.start) for p in procs]
    for t in threads:
        t.start()
    for t in threads:
        t.join(120)
    for p in procs:
        assert p.proc is not None and p.proc.poll() is None, p.log_path.read_text()[-2000:]


@contextmanager
def fleet(database_url: str, tmp_path: Path, apis: int = 1, workers: int = 2,
          worker_args: tuple[str, ...] = ("--rig", "sim"),
          env: dict[str, str] | None = None) -> Iterator[Fleet]:
    a = [ServerProcess(database_url, tmp_path / f"api{i}.log", "api") for i in range(apis)]
    w = [ServerProcess(database_url, tmp_path / f"worker{i}.log", "worker", worker_args)
         for i in range(workers)]
    for p in (*a, *w):
        p.env.update(env or {})
    try:
        a[0].start()  # migrates and creates the admin token first
        start_all([*a[1:], *w])
        yield Fleet(database_url, a, w)
    finally:
        for p in (*w, *a):
            if p.proc is not None and p.proc.poll() is None:
                try:
                    os.kill(p.pid, signal.SIGCONT)
                except ProcessLookupError:
                    pass
            p.stop()


def until(predicate: Callable[[], object], timeout_s: float, what: str) -> float:
    """Poll ``predicate`` until true; returns the seconds it took."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        if predicate():
            return time.monotonic() - t0
        time.sleep(0.02)
    raise AssertionError(f"{what} did not happen within {timeout_s} s")


def sqlite_write_locked(path: str | Path) -> bool:
    """True if another connection holds the SQLite file's write lock."""
    conn = sqlite3.connect(path, timeout=0.2, isolation_level=None)
    try:
        conn.execute("BEGIN IMMEDIATE")
        conn.execute("ROLLBACK")
        return False
    except sqlite3.OperationalError:
        return True
    finally:
        conn.close()


def hang(proc: ServerProcess, database_url: str, timeout_s: float = 20.0) -> None:
    """SIGSTOP ``proc`` — on SQLite outside its write transactions: a process stopped inside
    one holds the file's write lock and freezes every other process
    (``test_hung_worker_holds_sqlite_lock``), which is not what these tests are about."""
    deadline = time.monotonic() + timeout_s
    while True:
        os.kill(proc.pid, signal.SIGSTOP)
        if not database_url.startswith("sqlite"):
            return
        time.sleep(0.02)
        if not sqlite_write_locked(database_url.split("///", 1)[1]):
            return
        os.kill(proc.pid, signal.SIGCONT)
        assert time.monotonic() < deadline, "the process never left its write transactions"
        time.sleep(0.01)
