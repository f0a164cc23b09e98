"""A worker hung (SIGSTOP) *inside* one of its write transactions on SQLite.

Found (a limitation of SQLite, not fixable in the services): the worker writes many short
transactions (sample chunks, progress events, heartbeats), and about 3 % of SIGSTOPs (2 of
60 measured) land inside one. The stopped process then holds the file's write lock, and the
whole lab freezes until it wakes or dies: no other process can write — no recovery of its
item (its lease expires but nobody can mark it), no submission, no command, so **no abort
or e-stop reaches any worker**, also the live ones. (PostgreSQL ends such a session after
5 s idle in its transaction, ``db/engine.py``, and goes on.)

What the e-stop must still do, and does since ``fleet.estop_workers`` bounds its trip
through the database: answer at once that it is not confirmed ("use the hardware stop"),
instead of after the 10 s busy timeout; and be delivered when the lock is free, stopping the
runs and holding the queue. Before that fix the answer came after ~10 s (a 503 from the
busy timeout's error).
"""

from __future__ import annotations

import os
import random
import signal
import time
from pathlib import Path

import pytest

from tests.redteam_12.fleet import API, LONG_MOTION, fleet, sqlite_write_locked, until
from tests.vsl_lab.conftest import wait_item


def test_estop_while_a_hung_worker_holds_the_sqlite_write_lock(tmp_path: Path) -> None:
    db = tmp_path / "lab.sqlite3"
    with fleet(f"sqlite:///{db}", tmp_path, env={"VSL_LAB_WORKER_LEASE_S": "30"}) as f, \
            f.apis[0].client() as c:
        items = [c.post(f"{API}/queue/items", json=LONG_MOTION).json() for _ in range(2)]
        for it in items:
            wait_item(c, it["id"], states=("running",), timeout_s=30)
        hung = f.worker_of(items[0]["id"])
        rng = random.Random(12)
        deadline = time.monotonic() + 40.0
        while True:  # stop it until it is caught inside a write transaction
            os.kill(hung.pid, signal.SIGSTOP)
            time.sleep(0.03)
            if sqlite_write_locked(db):
                break
            os.kill(hung.pid, signal.SIGCONT)
            if time.monotonic() > deadline:
                pytest.skip("the worker was never caught inside a write transaction")
            time.sleep(rng.uniform(0.0, 0.05))
        try:
            t0 = time.monotonic()
            r = c.post(f"{API}/rig/estop", timeout=30)
            took = time.monotonic() - t0
            print(f"e-stop with the write lock held by a stopped worker: {r.status_code} "
                  f"after {took:.2f} s")
            assert r.status_code == 503 and "hardware stop" in r.json()["message"].lower()
            # its limit is 0.75 s; before the fix it waited out the 10 s busy timeout: 7 s
            # tells the two apart with room for a loaded machine
            assert took < 7.0, took
            assert sqlite_write_locked(db)  # the whole lab is frozen meanwhile
        finally:
            os.kill(hung.pid, signal.SIGCONT)
        for it in items:  # delivered once the lock is free
            assert wait_item(c, it["id"], timeout_s=15)["state"] == "aborted"
        until(lambda: c.get(f"{API}/queue").json()["paused"] is True, 15.0, "the pause")
