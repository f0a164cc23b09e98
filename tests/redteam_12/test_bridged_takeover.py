"""A second ``vsl-lab worker --rig bridge://…`` for the same rig while the first is hung
(SIGSTOP) past its lease: the second takes the rig; the first, when it wakes, must not drive
it any more (it finds its lease on the rig gone, and its item recovered).

Probed with the rig emulator as a real process (control of one client at a time, a
watchdog, 800 ms here). What holds: the second worker takes the rig, the first's item is
recovered, the woken first claims nothing, finds its rig lease gone and records nothing over
the item.

Found (1, fixed in ``services/fleet.py``): the woken first worker stays alive, with a live
lease, and every e-stop went to it too; its rig link is refused by the device ("another
client has control"), so it answered "not connected, use the hardware stop" and **every
e-stop from then on was a 503**, although the rig's one worker confirmed. Now the rig's
confirmation is its lease holder's; the former worker still gets the e-stop.

Found (2, fixed in session 4, ``services/worker.py``): the first worker never let go of the
rig: its bridge kept reconnecting to the device (refused as busy every few hundred ms, for as
long as it ran), so it competed with the rig's one worker for the link (should the holder's
link drop for a moment, the former worker might get control of the rig back). Now a worker
that lost the rig's lease closes its rig link once its items have ended, and ``vsl-lab
worker`` exits with status 3 (as when the rig is taken at its start).
"""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import pytest
from sqlalchemy import select

from tests.redteam_12.fleet import API, LONG_MOTION, fleet, hang, until
from tests.vsl_lab.conftest import ServerProcess, wait_item
from tests.vsl_lab.rig_peers import Emulator
from vsl_lab.db.models import QueueItem, RigLease

pytestmark = pytest.mark.both_databases(slow_postgresql=True)  # 15–18 s each


def _takeover(database_url: str, tmp_path: Path, then) -> None:  # type: ignore[no-untyped-def]
    """The first worker hung past its lease, a second one takes the rig, the first wakes;
    then ``then(fleet, client, emulator, first, second, item)`` (the second's item runs)."""
    emu = Emulator(tmp_path / "emulator.log", None, "--speed", "1", "--watchdog-ms", "800")
    # (800 ms: on a loaded machine a 200 ms watchdog stops the second's run now and then)
    emu.start()
    rig = f"bridge://127.0.0.1:{emu.port}"
    env = {"VSL_LAB_WORKER_LEASE_S": "2"}
    try:
        with fleet(database_url, tmp_path, workers=1, worker_args=("--rig", rig),
                   env=env) as f, f.apis[0].client() as c:
            first = f.workers[0]
            until(lambda: c.get(f"{API}/rig").json()["connected"], 20.0, "the rig link")
            one = c.post(f"{API}/queue/items", json=LONG_MOTION).json()
            wait_item(c, one["id"], states=("running",), timeout_s=30)
            hang(first, database_url)
            until(lambda: c.get(f"{API}/queue/items/{one['id']}").json()["state"]
                  == "interrupted", 15.0, "the recovery of the hung worker's item")
            second = ServerProcess(database_url, tmp_path / "second.log", "worker",
                                   ("--rig", rig))
            second.env.update(env)
            f.workers.append(second)
            second.start()  # the first's lease is over: the rig is the second's now
            until(lambda: c.get(f"{API}/rig").json()["connected"], 20.0,
                  "the second worker's rig link")
            two = c.post(f"{API}/queue/items", json=LONG_MOTION).json()
            wait_item(c, two["id"], states=("running",), timeout_s=30)
            assert f.worker_of(two["id"]) is second
            os.kill(first.pid, signal.SIGCONT)
            time.sleep(2.5)  # a couple of the first's heartbeats
            log = first.log_path.read_text()
            assert "lost the lease on the rig" in log, log[-2000:]
            with f.db()() as s:
                lease = s.get(RigLease, rig)
                assert lease is not None and lease.worker_id == f.worker_id_of(second)
                ones = s.scalar(select(QueueItem.state).where(QueueItem.id == one["id"]))
            assert ones == "interrupted"
            now = c.get(f"{API}/queue/items/{two['id']}").json()
            assert now["state"] == "running", (now, emu.log.read_text()[-3000:])
            then(f, c, emu, first, second, two)
    finally:
        emu.stop()


def test_a_second_bridged_worker_takes_a_hung_ones_rig_and_the_estop_is_its_to_confirm(
        database_url: str, tmp_path: Path) -> None:
    def then(f, c, emu, first, second, two):  # type: ignore[no-untyped-def]
        # the first worker woke, closed its rig link and exited (3: the rig is another's);
        # the e-stop is the second's to confirm (the rig's one worker)
        assert first.proc.wait(15) == 3, first.log_path.read_text()[-2000:]
        r = c.post(f"{API}/rig/estop")
        assert r.status_code == 200, r.text
        assert "confirmed" in r.json()["notes"][0], r.text
        assert wait_item(c, two["id"], timeout_s=10)["state"] == "aborted"

    _takeover(database_url, tmp_path, then)


def test_the_former_worker_lets_go_of_the_rig(database_url: str, tmp_path: Path) -> None:
    def then(f, c, emu, first, second, two):  # type: ignore[no-untyped-def]
        def refusals() -> int:
            return int(emu.log.read_text().count("another client has control"))

        before = refusals()
        time.sleep(3.0)
        assert refusals() == before, f"{refusals() - before} more refused connections"

    _takeover(database_url, tmp_path, then)
