"""A throwaway PostgreSQL server for the tests: ``initdb`` into a temporary directory, then
``pg_ctl`` on 127.0.0.1 and a free port; no system service, nothing left behind.

The binaries are found in ``$VSL_LAB_PG_BIN``, on ``PATH`` or under
``/usr/lib/postgresql/*/bin`` (Debian's ``postgresql`` package). ``initdb`` refuses to run as
root, so as root the server runs as the ``postgres`` system user (``runuser -u postgres``; the
Debian package creates that user). The server's ``TimeZone`` is Asia/Kathmandu (UTC+05:45),
so that a time stamp stored or read without its zone shows up hours and minutes off.
"""

from __future__ import annotations

import glob
import os
import shutil
import socket
import subprocess
import tempfile
import time
import uuid
from pathlib import Path

SERVER_TIMEZONE = "Asia/Kathmandu"


def find_bin(name: str) -> str:
    candidates = []
    if os.environ.get("VSL_LAB_PG_BIN"):
        candidates.append(str(Path(os.environ["VSL_LAB_PG_BIN"]) / name))
    candidates += sorted(glob.glob(f"/usr/lib/postgresql/*/bin/{name}"), reverse=True)
    on_path = shutil.which(name)
    if on_path:
        candidates.append(on_path)
    for c in candidates:
        if os.access(c, os.X_OK):
            return c
    raise RuntimeError(f"PostgreSQL's {name} not found (install Debian's postgresql package, "
                       "as .ci/run does, or set VSL_LAB_PG_BIN)")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class PostgresServer:
    """One server for the test session (one per xdist worker: its own folder and free port);
    :meth:`create_database` gives each test its own."""

    def __init__(self) -> None:
        self.bin_dir = Path(find_bin("initdb")).resolve().parent
        self.port = _free_port()
        # as root the server runs as postgres, which must reach the folder: under /tmp
        self.root = Path(tempfile.mkdtemp(prefix="vsl-lab-pg-",
                                          dir="/tmp" if os.geteuid() == 0 else None))
        self.data = self.root / "data"
        self.log = self.root / "server.log"
        self.as_user: list[str] = []
        if os.geteuid() == 0:  # initdb refuses root: run as the postgres system user
            self.as_user = ["runuser", "-u", "postgres", "--"]
            shutil.chown(self.root, "postgres")
        self.user = "postgres" if self.as_user else (os.environ.get("USER") or "postgres")

    def _run(self, *args: str) -> None:
        out = subprocess.run([*self.as_user, *args], capture_output=True, text=True, check=False)
        if out.returncode != 0:
            raise RuntimeError(f"{' '.join(args[:2])} failed: {out.stdout}\n{out.stderr}")

    def start(self) -> None:
        self._run(str(self.bin_dir / "initdb"), "-D", str(self.data), "-U", self.user,
                  "--auth=trust", "--encoding=UTF8", "--no-sync")
        opts = (f"-c listen_addresses=127.0.0.1 -c port={self.port} -c fsync=off "
                "-c synchronous_commit=off -c full_page_writes=off -c max_connections=300 "
                f"-c unix_socket_directories={self.root} -c timezone={SERVER_TIMEZONE}")
        self._run(str(self.bin_dir / "pg_ctl"), "-D", str(self.data), "-l", str(self.log),
                  "-o", opts, "-w", "-t", "60", "start")
        deadline = time.monotonic() + 30
        while True:
            try:
                with self.admin():
                    return
            except Exception:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.1)

    def stop(self) -> None:
        if self.data.exists():
            subprocess.run([*self.as_user, str(self.bin_dir / "pg_ctl"), "-D", str(self.data),
                            "-m", "immediate", "-w", "stop"], capture_output=True, check=False)
        shutil.rmtree(self.root, ignore_errors=True)

    def url(self, database: str = "postgres") -> str:
        return f"postgresql+psycopg://{self.user}@127.0.0.1:{self.port}/{database}"

    def admin(self):  # type: ignore[no-untyped-def]
        import psycopg

        return psycopg.connect(host="127.0.0.1", port=self.port, user=self.user,
                               dbname="postgres", autocommit=True)

    def create_database(self, template: str | None = None) -> str:
        """A new database, empty or a copy of ``template`` (which must have no sessions)."""
        name = f"t_{uuid.uuid4().hex[:16]}"
        copy = f' TEMPLATE "{template}"' if template else ""
        with self.admin() as conn:
            conn.execute(f'CREATE DATABASE "{name}"{copy}')
        return name

    def drop_database(self, name: str) -> None:
        with self.admin() as conn:
            conn.execute(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')
