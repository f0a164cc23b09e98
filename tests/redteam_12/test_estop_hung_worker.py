"""E-STOP while one of two workers is hung (SIGSTOP), sent to an API process without a worker.

Found: once the hung worker's lease had expired (its running item recovered as
``interrupted``), ``fleet.estop_workers`` no longer counted it — it sent it no e-stop and the
HTTP answer was **200, confirmed**, by the other worker's rig alone — although the hung
process is still there, still holds its rig, and resumes where it stopped when it wakes
(SIGCONT), with no e-stop waiting for it. Within its lease the same e-stop is correctly a
503 that names the hung worker (kept here as a regression test).

Expected (fixed in ``services/fleet.py``): a worker that never retired and whose process is
not known to be gone is still sent the e-stop; with no answer the e-stop is not confirmed
(503 "use the hardware stop", naming it), and when the worker wakes it finds the e-stop
first and stops its rig.
"""

from __future__ import annotations

import os
import signal
from pathlib import Path

import pytest
from sqlalchemy import select

from tests.redteam_12.fleet import API, LONG_MOTION, fleet, hang, until
from tests.vsl_lab.conftest import wait_item
from vsl_lab.db.models import Command

pytestmark = pytest.mark.both_databases(slow_postgresql=True)
LEASE = {"VSL_LAB_WORKER_LEASE_S": "2"}


def _two_running(f, c):  # type: ignore[no-untyped-def]
    one = c.post(f"{API}/queue/items", json=LONG_MOTION).json()
    two = c.post(f"{API}/queue/items", json=LONG_MOTION).json()
    wait_item(c, one["id"], states=("running",), timeout_s=30)
    wait_item(c, two["id"], states=("running",), timeout_s=30)
    hung, live = f.worker_of(one["id"]), f.worker_of(two["id"])
    assert hung is not live
    return one, two, hung, live


def test_estop_while_a_worker_is_hung_within_its_lease_is_not_confirmed(
        database_url: str, tmp_path: Path) -> None:
    with fleet(database_url, tmp_path, env={"VSL_LAB_WORKER_LEASE_S": "30"}) as f, \
            f.apis[0].client() as c:
        one, two, hung, live = _two_running(f, c)
        hang(hung, database_url)
        r = c.post(f"{API}/rig/estop")
        assert r.status_code == 503, r.text
        body = r.json()
        assert "hardware stop" in body["message"].lower()
        # the answer says which rig confirmed and which did not
        assert f"pid {hung.pid}) did not answer" in body["message"], body["message"]
        assert f"pid {live.pid}): the simulated rig stopped" in body["message"], body["message"]
        assert wait_item(c, two["id"], timeout_s=10)["state"] == "aborted"
        assert c.get(f"{API}/queue").json()["paused"] is True
        os.kill(hung.pid, signal.SIGCONT)  # it wakes and finds the e-stop waiting
        hung_id = f.worker_id_of(hung)
        until(lambda: _estop_answer(f, hung_id) is not None, 10.0, "the late e-stop")
        assert _estop_answer(f, hung_id) is True
        assert wait_item(c, one["id"], timeout_s=10)["state"] == "aborted"


def _estop_answer(f, worker_id: str) -> bool | None:  # type: ignore[no-untyped-def]
    with f.db()() as s:
        cmd = s.scalar(select(Command).where(Command.action == "estop",
                                             Command.worker_id == worker_id))
        if cmd is None or cmd.state != "done":
            return None
        return bool(cmd.result.get("confirmed"))


def test_estop_after_a_hung_workers_lease_expired_is_not_confirmed(
        database_url: str, tmp_path: Path) -> None:
    with fleet(database_url, tmp_path, env=LEASE) as f, f.apis[0].client() as c:
        one, two, hung, _live = _two_running(f, c)
        hang(hung, database_url)
        try:
            until(lambda: c.get(f"{API}/queue/items/{one['id']}").json()["state"]
                  == "interrupted", 15.0, "the recovery of the hung worker's item")
            r = c.post(f"{API}/rig/estop")
            # the hung process still holds its rig: nobody confirmed that rig stopped
            assert r.status_code == 503, r.text
            assert f"pid {hung.pid}" in r.json()["message"]
            assert wait_item(c, two["id"], timeout_s=10)["state"] == "aborted"
        finally:
            os.kill(hung.pid, signal.SIGCONT)
        hung_id = f.worker_id_of(hung)
        until(lambda: _estop_answer(f, hung_id) is not None, 10.0,
              "the woken worker's answer to the e-stop")
        assert _estop_answer(f, hung_id) is True
        status = c.get(f"{API}/rig").json()
        assert status["queue_held"], status
