"""``vsl-lab worker --rig sim --nice N`` lowers the simulated worker's CPU priority (real
processes, the niceness read from /proc); a bridged rig's worker refuses the option."""

import os
import subprocess
import sys
from pathlib import Path

from tests.vsl_lab.conftest import ROOT, ServerProcess, wait_item


def _niceness(pid: int) -> int:
    return int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[16])


def test_a_simulated_worker_runs_items_at_the_lower_priority(tmp_path):
    db = tmp_path / "lab.sqlite3"
    api = ServerProcess(db, tmp_path / "api.log", "api")
    worker = ServerProcess(db, tmp_path / "worker.log", "worker", ("--rig", "sim", "--nice", "7"))
    api.start()
    try:
        worker.start()
        assert _niceness(worker.pid) == min(19, os.nice(0) + 7)
        assert f"nice {min(19, os.nice(0) + 7)}" in worker.log_path.read_text()
        with api.client() as c:
            item = c.post("/api/v1/queue/items", json={"kind": "impact", "record_s": 0.05})
            assert wait_item(c, item.json()["id"])["state"] == "completed"
        assert _niceness(api.pid) == os.nice(0)  # the API keeps its priority
    finally:
        worker.stop()
        api.stop()


def _worker(tmp_path: Path, *args: str) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "VSL_LAB_DATABASE_URL": f"sqlite:///{tmp_path / 'lab.sqlite3'}"}
    return subprocess.run([sys.executable, "-m", "vsl_lab.cli", "worker", *args], env=env,
                          cwd=ROOT, capture_output=True, text=True, timeout=60)


def test_a_bridged_worker_refuses_nice(tmp_path):
    done = _worker(tmp_path, "--rig", "bridge://127.0.0.1:9", "--nice", "5")
    assert done.returncode == 2
    assert "--nice is for a simulated rig only" in done.stderr and "bridge://" in done.stderr
    assert not (tmp_path / "lab.sqlite3").exists()  # refused before touching the database


def test_nice_out_of_range_is_a_usage_error(tmp_path):
    for value in ("25", "-3", "x"):
        done = _worker(tmp_path, "--rig", "sim", "--nice", value)
        assert done.returncode == 2
        assert f"--nice: must be an integer from 0 to 19, got '{value}'" in done.stderr
