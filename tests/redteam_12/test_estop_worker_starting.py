"""A worker that starts while an E-STOP waits for a hung worker's answer (issue 19, finding 7).

Found: the e-stop read the live workers, sent each its command, waited for their answers and
only then wrote the queue's pause. A worker registering in that window (a supervisor
restarting it, say) got neither the command nor the pause: with one worker hung (SIGSTOP, so
the e-stop waits its whole time limit), a worker started then claimed the next item about
100 ms after the press and was still running it after the answer.

Expected (``services/estop_barrier.py``): the e-stop commits the queue's pause and its
in-flight marker before it reads the workers; the late worker sees them and claims nothing
until an operator resumes — and then it does claim (it could all along).
"""

from __future__ import annotations

import subprocess
import sys
import threading
import time
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

import httpx
import pytest
from sqlalchemy import select

from tests.redteam_12.fleet import API, LONG_MOTION, Fleet, fleet, hang, until
from tests.vsl_lab.conftest import ROOT, ServerProcess, wait_item
from vsl_lab.db.models import Command, QueueItem, WorkerLease

pytestmark = [pytest.mark.both_databases(slow_postgresql=True), pytest.mark.safety]
ENV = {"VSL_LAB_WORKER_LEASE_S": "60", "VSL_LAB_ESTOP_TIMEOUT_S": "4"}
"""The hung worker stays live (so the e-stop waits for it) for the whole test, and the e-stop
waits 4 s for it: the late worker, its imports done before the press, registers within that
window (0.08-0.19 s after its gate opens on a quiet machine; the test fails, and says so, if
it registered later than a second before the e-stop's answer)."""


class GatedWorker(ServerProcess):
    """``vsl-lab worker --rig sim`` whose imports are done before :meth:`start` returns, and
    which registers and runs once :meth:`open` is called (``gated_worker``)."""

    def __init__(self, db: str, log_path: Path) -> None:
        super().__init__(db, log_path, "worker", ("--rig", "sim"))
        self.gate = log_path.with_suffix(".gate")
        self.env["VSL_TEST_START_GATE"] = str(self.gate)

    def _wait_for(self, line: str, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while line not in self.log_path.read_text():
            assert self.proc is not None
            if self.proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(self.log_path.read_text()[-2000:])
            time.sleep(0.01)

    def start(self, timeout_s: float = 60.0) -> None:
        log = self.log_path.open("ab")
        self.proc = subprocess.Popen([sys.executable, "-m", "tests.redteam_12.gated_worker",
                                      "worker", *self.args], env=self.env, stdout=log,
                                     stderr=subprocess.STDOUT, cwd=ROOT)
        self._wait_for("gated: waiting for the gate", timeout_s)

    def open(self, timeout_s: float = 60.0) -> None:
        self.gate.touch()
        self._wait_for("VSL Lab worker ", timeout_s)


def _estop_sent_to(f: Fleet, worker_id: str) -> bool:
    with f.db()() as s:
        return s.scalar(select(Command.id).where(Command.action == "estop",
                                                 Command.worker_id == worker_id)) is not None


def _lease(f: Fleet, proc: ServerProcess) -> WorkerLease | None:
    with f.db()() as s:
        return s.scalar(select(WorkerLease).where(WorkerLease.pid == proc.pid))


def _started_since(f: Fleet, t: datetime) -> list[tuple[int, str | None, str]]:
    with f.db()() as s:
        return [(it.id, it.worker_id, it.state) for it in s.scalars(
            select(QueueItem).where(QueueItem.started_at >= t))]


def test_a_worker_started_during_an_estop_claims_nothing_until_resumed(
        database_url: str, tmp_path: Path) -> None:
    with fleet(database_url, tmp_path, workers=1, env=ENV) as f, f.apis[0].client() as c:
        busy = c.post(f"{API}/queue/items", json=LONG_MOTION).json()
        wait_item(c, busy["id"], states=("running",), timeout_s=30)
        waiting = c.post(f"{API}/queue/items", json={"kind": "impact"}).json()
        hung = f.workers[0]
        hung_id = f.worker_id_of(hung)
        hang(hung, database_url)
        late = GatedWorker(database_url, tmp_path / "late.log")
        late.env.update(ENV)
        late.start()  # its imports done; it registers once the gate opens
        answer: dict[str, Any] = {}
        pressed_at = datetime.now(UTC)

        def press() -> None:
            with f.apis[0].client() as c2:
                answer["r"] = c2.post(f"{API}/rig/estop", timeout=60)
                answer["at"] = datetime.now(UTC)

        presser = threading.Thread(target=press)
        presser.start()
        try:
            until(lambda: _estop_sent_to(f, hung_id), 10.0, "the e-stop's command")
            t_open = time.monotonic()
            late.open()  # returns once it registered and its threads run
            print(f"the late worker registered {time.monotonic() - t_open:.2f} s after the "
                  "gate opened")
            assert presser.is_alive(), "the worker took longer to start than the e-stop's wait"
            presser.join(60)
            r: httpx.Response = answer["r"]
            assert r.status_code == 503, r.text  # the hung worker did not answer
            assert f"pid {hung.pid}) did not answer" in r.json()["message"], r.text
            late_lease = _lease(f, late)
            assert late_lease is not None
            # it had the window to claim in: its loop tries every 0.25 s, so a second is four
            # tries (otherwise a pause written only after the answers could pass unseen)
            window = answer["at"] - late_lease.started_at
            assert window > timedelta(seconds=1), (
                f"the late worker registered only {window} before the answer: too late to "
                "show anything; the machine is too slow for this test's 4 s e-stop wait")
            # its loop tries to claim every 0.25 s: give it two heartbeats (one a second) past
            # the answer
            until(lambda: (lease := _lease(f, late)) is not None
                  and lease.heartbeat_at > answer["at"] + timedelta(seconds=2), 30.0,
                  "two of the late worker's heartbeats after the answer")
            assert _started_since(f, pressed_at) == [], "an item started after the e-stop"
            assert c.get(f"{API}/queue/items/{waiting['id']}").json()["state"] == "queued"
            assert c.get(f"{API}/queue").json()["paused"] is True
            # an operator resumes: the late worker could claim all along, and now does
            assert c.post(f"{API}/queue/resume").status_code == 200
            item = wait_item(c, waiting["id"], states=("running", "completed"), timeout_s=30)
            with f.db()() as s:
                row = s.get(QueueItem, item["id"])
                assert row is not None and row.worker_id == late_lease.id
        finally:
            presser.join(60)
            late.stop()
