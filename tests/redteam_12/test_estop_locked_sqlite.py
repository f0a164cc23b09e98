"""E-STOP through an API process (no worker of its own) while another connection holds the
SQLite file's write lock for a few seconds (a long write: a bulk delete, a migration, a
stuck script; ``BEGIN IMMEDIATE`` here).

Found: the e-stop's commands cannot be written until the lock is released (the busy timeout
is 10 s), so the HTTP answer waited for the lock — here ~4 s — and then said **200,
confirmed**, although no rig had been told to stop within ``VSL_LAB_ESTOP_TIMEOUT_S`` (the
arm moved on for the whole lock). The answer must come within about the e-stop's time limit
and say "use the hardware stop"; the e-stop is still delivered when the database is free,
and the queue is held.
"""

from __future__ import annotations

import sqlite3
import threading
import time
from pathlib import Path

import httpx

from tests.redteam_12.fleet import API, LONG_MOTION, fleet, until
from tests.vsl_lab.conftest import wait_item

LOCK_S = 8.0


def test_estop_while_the_sqlite_file_is_locked_answers_at_once_and_is_delivered_later(
        tmp_path: Path) -> None:
    db = tmp_path / "lab.sqlite3"
    with fleet(f"sqlite:///{db}", tmp_path, workers=1) as f, f.apis[0].client() as c:
        item = c.post(f"{API}/queue/items", json=LONG_MOTION).json()
        wait_item(c, item["id"], states=("running",), timeout_s=30)
        locked, answered, released = threading.Event(), threading.Event(), threading.Event()

        def hold_lock() -> None:
            # held until the e-stop has answered (or LOCK_S at most): on a loaded machine the
            # answer may take longer than the lock would have lasted, so "it did not wait for
            # the lock" is checked by order (answered while held), not by the clock
            conn = sqlite3.connect(db, timeout=30, isolation_level=None)
            conn.execute("BEGIN IMMEDIATE")
            locked.set()
            answered.wait(LOCK_S)
            released.set()
            conn.execute("ROLLBACK")
            conn.close()

        holder = threading.Thread(target=hold_lock)
        holder.start()
        assert locked.wait(10)
        t0 = time.monotonic()
        try:
            r = c.post(f"{API}/rig/estop", timeout=30)
        except httpx.HTTPError as exc:
            raise AssertionError(f"no answer: {exc}") from exc
        took = time.monotonic() - t0
        held_at_answer = not released.is_set()
        answered.set()
        print(f"e-stop answered {r.status_code} after {took:.2f} s (lock held up to "
              f"{LOCK_S:g} s)")
        holder.join()
        # the time limit is 0.5 s + 0.25 s for the trip through the database; the lock is
        # held for up to LOCK_S = 8 s, under the 10 s busy timeout: an answer that waited for
        # the lock (as before the fix) comes after its release
        assert held_at_answer, (took, r.status_code, r.text)
        assert r.status_code == 503 and "hardware stop" in r.json()["message"].lower(), r.text
        # delivered once the database is free: the run stops, the queue is held
        assert wait_item(c, item["id"], timeout_s=10)["state"] == "aborted"
        until(lambda: c.get(f"{API}/queue").json()["paused"] is True, 15.0,
              "the queue paused in the database")
        until(lambda: c.get(f"{API}/rig").json()["queue_held"], 5.0, "the worker's hold")
