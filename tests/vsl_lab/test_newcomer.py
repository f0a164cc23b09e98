"""A newcomer's first minutes, with real processes: the first admin token in its own block and in
an owner-only file; ``token create`` only on a database a server uses; the CLI against a
server that is down; the README's CLI examples as written."""

from __future__ import annotations

import os
import re
import shlex
import stat
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest

from tests.vsl_lab.conftest import ADMIN, ROOT, ServerProcess, free_port
from vsl_lab.client import LabClient

CLI = [sys.executable, "-m", "vsl_lab.cli"]


def run_cli(*args: str, env: dict[str, str] | None = None, cwd: Path = ROOT
            ) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*CLI, *args], env=env or dict(os.environ), cwd=cwd,
                          capture_output=True, text=True, timeout=300, check=False)


def _env(db: Path, **extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("VSL_LAB_")}
    return {**env, "VSL_LAB_DATABASE_URL": f"sqlite:///{db}", "VSL_LAB_VIEWER_ENABLED": "false",
            "VSL_LAB_LOG_LEVEL": "warning", **extra}


def _serve_until_healthy(env: dict[str, str], out: Path) -> subprocess.Popen[bytes]:
    port = env["VSL_LAB_PORT"]
    proc = subprocess.Popen([*CLI, "serve"], env=env, cwd=ROOT, stdout=out.open("wb"),
                            stderr=subprocess.STDOUT)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        assert proc.poll() is None, out.read_text()
        try:
            if httpx.get(f"http://127.0.0.1:{port}/api/v1/health", timeout=1).status_code == 200:
                return proc
        except httpx.HTTPError:
            pass
        time.sleep(0.1)
    proc.kill()
    raise AssertionError("the server did not start")


def _stop(proc: subprocess.Popen[bytes]) -> None:
    proc.terminate()
    try:
        proc.wait(30)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(10)


def test_first_admin_token_is_in_its_own_block_and_an_owner_only_file(tmp_path: Path) -> None:
    db = tmp_path / "lab" / "lab.sqlite3"
    env = _env(db, VSL_LAB_PORT=str(free_port()))
    out = tmp_path / "serve.out"
    proc = _serve_until_healthy(env, out)
    try:
        text = out.read_text()
        block = re.search(r"^=+\n(.*?)^=+$", text, re.M | re.S)
        assert block is not None, text
        assert "ADMIN TOKEN" in block.group(1)
        token = re.search(r"^\s+(vsl_\S+)$", block.group(1), re.M)
        assert token is not None, block.group(1)
        secret = token.group(1)
        path = db.with_name("lab.admin-token")
        assert str(path.resolve()) in block.group(1)  # the output says where
        assert path.read_text().strip() == secret
        assert stat.S_IMODE(path.stat().st_mode) == 0o600
        me = httpx.get(f"http://127.0.0.1:{env['VSL_LAB_PORT']}/api/v1/me",
                       headers={"Authorization": f"Bearer {secret}"})
        assert me.status_code == 200 and me.json()["role"] == "admin"
    finally:
        _stop(proc)
    path.write_text("kept\n")  # a second start makes no token and leaves the file alone
    proc = _serve_until_healthy(env, out)
    _stop(proc)
    assert "ADMIN TOKEN" not in out.read_text() and path.read_text() == "kept\n"


def test_token_file_setting_and_existing_file_made_owner_only(tmp_path: Path) -> None:
    target = tmp_path / "secrets" / "first-token"
    target.parent.mkdir()
    target.write_text("old")
    target.chmod(0o644)
    env = _env(tmp_path / "db.sqlite3", VSL_LAB_PORT=str(free_port()),
               VSL_LAB_ADMIN_TOKEN_FILE=str(target))
    proc = _serve_until_healthy(env, tmp_path / "serve.out")
    _stop(proc)
    assert target.read_text().startswith("vsl_")
    assert stat.S_IMODE(target.stat().st_mode) == 0o600


def test_token_create_refuses_a_database_no_server_uses(tmp_path: Path) -> None:
    missing = tmp_path / "nowhere" / "lab.sqlite3"
    out = run_cli("token", "create", "--role", "operator", env=_env(missing), cwd=tmp_path)
    assert out.returncode == 2 and out.stdout == ""
    assert len(out.stderr.strip().splitlines()) == 1 and "Traceback" not in out.stderr
    assert "no database file" in out.stderr and "--create" in out.stderr
    assert not missing.parent.exists() and not (tmp_path / "data").exists()

    empty = tmp_path / "empty.sqlite3"
    import sqlite3
    sqlite3.connect(empty).close()  # a file, but no schema
    out = run_cli("token", "create", "--role", "viewer", env=_env(empty), cwd=tmp_path)
    assert out.returncode == 2 and "no VSL Lab schema" in out.stderr

    out = run_cli("token", "create", "--role", "viewer", "--create", env=_env(missing),
                  cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().startswith("vsl_") and missing.exists()
    assert "viewer token" in out.stderr


def test_token_create_on_the_servers_database_is_accepted(tmp_path: Path) -> None:
    srv = ServerProcess(tmp_path / "lab.sqlite3", tmp_path / "server.log")
    srv.start()
    try:
        out = run_cli("token", "create", "--role", "viewer", env=srv.env)
        assert out.returncode == 0, out.stderr
        r = httpx.get(f"{srv.url}/api/v1/me",
                      headers={"Authorization": f"Bearer {out.stdout.strip()}"})
        assert r.status_code == 200 and r.json()["role"] == "viewer"
    finally:
        srv.stop()


@pytest.mark.parametrize("command", [["runs"], ["queue"], ["runs", "--sort", "-hic15"],
                                     ["export", "3"]])
def test_a_server_that_is_down_gives_one_line(command: list[str]) -> None:
    url = f"http://127.0.0.1:{free_port()}"
    out = run_cli(*command, "--url", url, "--token", ADMIN)
    assert out.returncode == 3, out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in out.stderr
    assert f"cannot reach the VSL Lab server at {url}" in lines[0]


def _readme_cli_block() -> list[str]:
    readme = (ROOT / "README.md").read_text()
    block = readme.split("**CLI**", 1)[1].split("```", 2)[1]
    return [line.split("#")[0].strip() for line in block.strip().splitlines() if line.strip()]


def test_readme_cli_examples_work_as_written(tmp_path: Path) -> None:
    srv = ServerProcess(tmp_path / "lab.sqlite3", tmp_path / "server.log")
    srv.start()
    env = {**srv.env, "VSL_LAB_URL": srv.url, "VSL_LAB_TOKEN": ADMIN}
    try:
        lines = _readme_cli_block()
        assert any("--sort -hic15" in line for line in lines)
        for line in lines:
            args = shlex.split(line)
            assert args[0] == "vsl-lab", line
            if args[1] == "export":  # the README's run id: use one that exists
                listed = httpx.get(f"{srv.url}/api/v1/runs", params={"sort": "id", "limit": 1},
                                   headers={"Authorization": f"Bearer {ADMIN}"}).json()
                args[2] = str(listed["items"][0]["id"])
            out = run_cli(*args[1:], env=env, cwd=tmp_path if args[1] == "export" else ROOT)
            assert out.returncode == 0, (line, out.stderr)
            assert "Traceback" not in out.stderr
            if args[1] == "runs":
                assert re.search(r"^\d+ run\(s\) match", out.stdout, re.M), out.stdout
    finally:
        srv.stop()


def test_runs_prints_the_total_not_the_rows_shown(tmp_path: Path) -> None:
    srv = ServerProcess(tmp_path / "lab.sqlite3", tmp_path / "server.log")
    srv.start()
    env = {**srv.env, "VSL_LAB_URL": srv.url, "VSL_LAB_TOKEN": ADMIN}
    try:
        with LabClient(srv.url, ADMIN) as lab:
            assert "hic15" in {m["name"] for m in lab.registry()["metrics"]}
            specs = lab.expand_sweep({"kind": "impact", "store_series": False},
                                     "impact_speed_m_s", 0.2, 0.4, 0.1)
            assert [s["impact_speed_m_s"] for s in specs] == [0.2, 0.3, 0.4]
            lab.submit_batch(specs)
        with srv.client() as http:
            deadline = time.monotonic() + 120
            while http.get("/api/v1/runs", params={"filter": "status = 'completed'"}
                           ).json()["count"] < 3:
                assert time.monotonic() < deadline
                time.sleep(0.2)
        out = run_cli("runs", "--sort", "-impact_speed_m_s", "--limit", "2", env=env)
        assert out.returncode == 0, out.stderr
        lines = out.stdout.strip().splitlines()
        assert lines[-1] == "3 run(s) match; showing the first 2 (--limit)"
        speeds = [line.split()[6] for line in lines[1:-1]]
        assert speeds == ["0.4", "0.3"]  # sorted descending, as --sort -… asks
        out = run_cli("sweep", "impact", "--field", "impact_speed_m_s", "--start", "0.5",
                      "--stop", "0.1", "--step", "0.1", env=env)
        assert out.returncode == 2 and "step: " in out.stderr and "use -0.1" in out.stderr
        out = run_cli("sweep", "impact", "--field", "impact_speed_m_s", "--start", "0.5",
                      "--stop", "0.1", "--step", "-0.2", "--dry-run", env=env)
        assert out.returncode == 0 and out.stdout.strip() == "impact_speed_m_s = 0.5, 0.3, 0.1"
        out = run_cli("runs", "--filter", "kind = 'motion'", env=env)
        assert out.returncode == 0 and out.stdout.strip().splitlines()[-1] == "0 run(s) match"
        out = run_cli("runs", "--columns", "all", env=env)  # columns as wide as their names
        header, first = out.stdout.splitlines()[:2]
        assert len(header) == len(first) and "tracking_error_rms_rad" in header
        out = run_cli("runs", "--columns", "id,hic15,colour", env=env)
        assert out.returncode == 2 and "colour" in out.stderr and "Traceback" not in out.stderr
        out = run_cli("runs", "--columns", "all", "--filter", "covering = 'RIGID'", env=env)
        assert out.returncode == 0 and "peak_head_accel_g" in out.stdout
        assert out.stdout.strip().splitlines()[-1] == "3 run(s) match"
    finally:
        srv.stop()


def test_token_create_on_postgresql_needs_a_migrated_database(postgres, tmp_path: Path) -> None:
    name = postgres.create_database()  # exists, but no server has used it
    try:
        env = {**_env(tmp_path / "unused.sqlite3"), "VSL_LAB_DATABASE_URL": postgres.url(name)}
        out = run_cli("token", "create", "--role", "viewer", env=env)
        assert out.returncode == 2 and "no VSL Lab schema" in out.stderr, out.stderr
        missing = {**env, "VSL_LAB_DATABASE_URL": postgres.url(name + "_nope")}
        out = run_cli("token", "create", "--role", "viewer", env=missing)
        assert out.returncode == 2 and "cannot open the database" in out.stderr, out.stderr
        assert len(out.stderr.strip().splitlines()) == 1
        out = run_cli("token", "create", "--role", "viewer", "--create", env=env)
        assert out.returncode == 0 and out.stdout.startswith("vsl_"), out.stderr
        out = run_cli("token", "create", "--role", "operator", env=env)  # now migrated
        assert out.returncode == 0, out.stderr
    finally:
        postgres.drop_database(name)
