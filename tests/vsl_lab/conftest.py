"""Fixtures: an in-process app and real server processes, on a temporary SQLite file — and, in
modules marked ``both_databases``, on a throwaway PostgreSQL server too (``tests/vsl_lab/pg.py``;
each test gets its own database)."""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
from fastapi.testclient import TestClient

from tests.vsl_lab.pg import PostgresServer
from vsl_lab.api.app import create_app
from vsl_lab.settings import Settings

ADMIN = "vsl_admin_token_for_tests_0123456789"
ROOT = Path(__file__).resolve().parents[2]
RIG_SECRET = "vsl-lab-test-rig-secret-0123456789"
"""The rig link's shared secret in tests (server processes and emulators get it by env)."""


def auth(token: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {token}"}


DATABASES = ("sqlite", "postgresql")


def pytest_generate_tests(metafunc: pytest.Metafunc) -> None:
    """``database_url`` is SQLite, or both SQLite and PostgreSQL in modules (or tests) marked
    ``both_databases``."""
    marker = metafunc.definition.get_closest_marker("both_databases")
    if "database_url" in metafunc.fixturenames and marker is not None:
        if marker.kwargs.get("slow_postgresql"):  # a long test: PostgreSQL in `make test-slow`
            kinds: list[Any] = ["sqlite", pytest.param("postgresql", marks=pytest.mark.slow)]
            metafunc.parametrize("database_kind", kinds, indirect=True)
        else:
            metafunc.parametrize("database_kind", DATABASES, indirect=True)


@pytest.fixture(scope="session")
def postgres() -> Iterator[PostgresServer]:
    """One throwaway PostgreSQL server for the session (TimeZone Asia/Kathmandu)."""
    srv = PostgresServer()
    srv.start()
    yield srv
    srv.stop()


@pytest.fixture
def database_kind(request: pytest.FixtureRequest) -> str:
    return str(getattr(request, "param", "sqlite"))


@pytest.fixture(scope="session")
def sqlite_template(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """An SQLite file migrated to head once per session (per xdist worker), copied per test."""
    from vsl_lab.db.migrate import upgrade

    path = tmp_path_factory.mktemp("template") / "lab.sqlite3"
    upgrade(f"sqlite:///{path}")
    return path


@pytest.fixture(scope="session")
def postgres_template(postgres: PostgresServer) -> str:
    """A database on the session's PostgreSQL migrated to head once, the template of each
    test's database (``CREATE DATABASE … TEMPLATE``)."""
    from vsl_lab.db.migrate import upgrade

    name = postgres.create_database()
    upgrade(postgres.url(name))
    return name


@pytest.fixture
def database_url(database_kind: str, tmp_path: Path,
                 request: pytest.FixtureRequest) -> Iterator[str]:
    """A fresh database: an SQLite file, or a new database on the session's PostgreSQL,
    already migrated to head (a copy of the session's template) unless the test is marked
    ``empty_database``."""
    empty = request.node.get_closest_marker("empty_database") is not None
    if database_kind == "sqlite":
        path = tmp_path / "lab.sqlite3"
        if not empty:
            shutil.copyfile(request.getfixturevalue("sqlite_template"), path)
        yield f"sqlite:///{path}"
        return
    pg: PostgresServer = request.getfixturevalue("postgres")
    name = pg.create_database(None if empty else request.getfixturevalue("postgres_template"))
    yield pg.url(name)
    pg.drop_database(name)


@pytest.fixture
def settings(database_url: str, tmp_path: Path) -> Settings:
    # the run series beside the SQLite file by default; for PostgreSQL in the test's folder
    store = None if database_url.startswith("sqlite") else str(tmp_path / "series")
    return Settings(database_url=database_url, viewer_enabled=False,
                    bootstrap_token=ADMIN, chunk_seconds=0.25, artifacts_url=store)


@pytest.fixture
def client(settings: Settings) -> Iterator[TestClient]:
    with TestClient(create_app(settings)) as c:
        c.headers.update(auth(ADMIN))
        yield c


def make_token(client: TestClient, role: str) -> str:
    r = client.post("/api/v1/tokens", json={"name": f"{role}-user", "role": role})
    assert r.status_code == 201, r.text
    return str(r.json()["token"])


def wait_item(client: TestClient | httpx.Client, item_id: int, timeout_s: float = 180.0,
              states: tuple[str, ...] = ("completed", "failed", "aborted", "cancelled",
                                         "interrupted")) -> dict:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        item = client.get(f"/api/v1/queue/items/{item_id}").json()
        if item["state"] in states:
            return item
        time.sleep(0.05)
    raise AssertionError(f"item {item_id} did not reach {states}: {item}")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class ServerProcess:
    """``vsl-lab serve`` (or ``api``, or ``worker``: ``command``) in a subprocess on a free port
    with its own database (a file path for SQLite, or a URL)."""

    def __init__(self, db: Path | str, log_path: Path, command: str = "serve",
                 args: tuple[str, ...] = ()) -> None:
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.database_url = db if isinstance(db, str) else f"sqlite:///{db}"
        self.command, self.args = command, args
        self.env = {**os.environ, "VSL_LAB_DATABASE_URL": self.database_url,
                    "VSL_LAB_PORT": str(self.port), "VSL_LAB_VIEWER_ENABLED": "false",
                    "VSL_LAB_BOOTSTRAP_TOKEN": ADMIN, "VSL_LAB_LOG_LEVEL": "warning",
                    "VSL_LAB_RIG_SECRET": RIG_SECRET}
        if not self.database_url.startswith("sqlite"):  # series beside the log, shared
            self.env["VSL_LAB_ARTIFACTS_URL"] = str(log_path.parent / "series")
        self.log_path = log_path
        self.proc: subprocess.Popen[bytes] | None = None

    def start(self, timeout_s: float = 180.0) -> None:
        offset = self.log_path.stat().st_size if self.log_path.exists() else 0
        log = self.log_path.open("ab")
        self.proc = subprocess.Popen([sys.executable, "-m", "vsl_lab.cli", self.command,
                                      *self.args], env=self.env, stdout=log,
                                     stderr=subprocess.STDOUT, cwd=ROOT)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"server exited: {self.log_path.read_text()[-2000:]}")
            if self.command == "worker":
                if "VSL Lab worker " in self.log_path.read_text()[offset:]:
                    return
            else:
                try:
                    if httpx.get(f"{self.url}/api/v1/health", timeout=1).status_code == 200:
                        return
                except httpx.HTTPError:
                    pass
            time.sleep(0.1)
        raise RuntimeError("server did not start")

    @property
    def pid(self) -> int:
        assert self.proc is not None
        return self.proc.pid

    def client(self) -> httpx.Client:
        return httpx.Client(base_url=self.url, headers=auth(ADMIN), timeout=30)

    def kill(self) -> None:
        """SIGKILL: no shutdown code runs."""
        assert self.proc is not None
        self.proc.kill()
        self.proc.wait(10)

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(30)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(10)


@pytest.fixture
def server(tmp_path: Path, database_url: str) -> Iterator[ServerProcess]:
    srv = ServerProcess(database_url, tmp_path / "server.log")
    srv.start()
    yield srv
    srv.stop()
