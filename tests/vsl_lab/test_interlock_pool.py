"""The interlock's process pool does not outlive its lab: a server killed hard (SIGKILL, as
the OOM killer does) left its pool processes waiting for tasks forever (seen after the fleet
tests, which kill servers)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

from tests.waiting import wait_for

ROOT = Path(__file__).resolve().parents[2]

PARENT = """
import os, sys
from vsl_lab.services.interlock_pool import interlock_executor
pool = interlock_executor(2)
pids = {pool.submit(os.getpid).result() for _ in range(20)}
print(" ".join(map(str, sorted(pids))), flush=True)
sys.stdin.read()  # held until killed
"""


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie is dead too
        return Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"
    except FileNotFoundError:
        return False


def test_the_pool_processes_exit_when_their_lab_is_killed_hard():
    env = {**os.environ, "PYTHONPATH": str(ROOT / "backend")}
    parent = subprocess.Popen([sys.executable, "-c", PARENT], stdin=subprocess.PIPE,
                              stdout=subprocess.PIPE, text=True, env=env, cwd=ROOT)
    try:
        assert parent.stdout is not None
        pids = [int(p) for p in parent.stdout.readline().split()]
        assert pids and all(_alive(p) for p in pids), pids
        parent.send_signal(signal.SIGKILL)
        parent.wait(30)
        wait_for(lambda: not any(_alive(p) for p in pids), 30,
                 f"the pool processes {pids} exiting after their parent was killed")
    finally:
        parent.kill()
